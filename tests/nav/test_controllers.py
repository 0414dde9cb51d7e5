"""Controllers on a kinematic unicycle: they converge onto the path within the limits."""

from __future__ import annotations

import numpy as np
import pytest

from nav_stack.control.lqr import LqrController
from nav_stack.control.pure_pursuit import PurePursuit
from nav_stack.geometry import quat_from_euler
from nav_stack.messages import Mission, PoseEstimate
from nav_stack.planning.path import PlannedPath
from nav_stack.planning.planners import SerpentinePlanner
from tests.nav.test_vector_map_and_planners import context, straight_alleys


def drive(controller, path: PlannedPath, start: tuple[float, float, float], seconds: float):
    """Unicycle at 50 Hz, first-order lag of 0.1 s on both velocities."""
    x, y, yaw = start
    v = w = 0.0
    dt = 0.02
    controller.reset(path)
    rows = []
    for k in range(int(seconds / dt)):
        estimate = PoseEstimate(
            k * dt, np.array([x, y, 0.0]), quat_from_euler(0, 0, yaw), np.zeros((6, 6)), "rtk"
        )
        cmd = controller.command(estimate, k * dt)
        rows.append((x, y, cmd.linear_mps, cmd.angular_radps))
        if controller.finished:
            break
        v += (cmd.linear_mps - v) * dt / 0.1
        w += (cmd.angular_radps - w) * dt / 0.1
        x, y, yaw = x + v * np.cos(yaw) * dt, y + v * np.sin(yaw) * dt, yaw + w * dt
    return np.array(rows)


@pytest.mark.parametrize("make", [lambda c: PurePursuit(c), lambda c: LqrController(c)])
def test_converges_from_a_half_metre_offset_and_holds_the_line(make) -> None:
    path = SerpentinePlanner(context()).plan(straight_alleys(1, 40.0), (0, 3, 0), Mission((0,)))
    rows = drive(make(context()), path, (0.0, 3.5, 0.0), 60.0)
    lateral = np.abs(rows[:, 1] - 3.0)
    after = rows[:, 0] > 15.0
    assert lateral[after].max() < 0.01
    assert np.abs(rows[:, 2]).max() <= 1.5 and np.abs(rows[:, 3]).max() <= 1.5


@pytest.mark.parametrize("make", [lambda c: PurePursuit(c), lambda c: LqrController(c)])
def test_follows_a_u_turn_and_stops_at_the_end(make) -> None:
    path = SerpentinePlanner(context()).plan(straight_alleys(2), (0, 3, 0), Mission((0, 1)))
    controller = make(context())
    rows = drive(controller, path, (0.0, 3.0, 0.0), 120.0)
    assert controller.finished
    np.testing.assert_allclose(rows[-1, :2], path.points_xy_m[-1], atol=0.2)
    from orchard_sim.scoring.navigation import project_on_path

    _, lateral, _ = project_on_path(path, rows[:, :2])
    assert np.abs(lateral).max() < 0.25  # the U-turn is not cut by more than a quarter metre
    assert np.abs(lateral).mean() < 0.03


def test_pure_pursuit_look_ahead_scales_with_speed_within_bounds() -> None:
    pp = PurePursuit(context(), lookahead_gain_s=5.5, min_lookahead_m=2.0, max_lookahead_m=7.0)
    assert pp.lookahead_at(1.0) == pytest.approx(5.5)
    assert pp.lookahead_at(0.2) == pytest.approx(2.0)
    assert pp.lookahead_at(1.5) == pytest.approx(7.0)
    assert PurePursuit(context(), lookahead_m=3.0).lookahead_at(1.5) == 3.0
    with pytest.raises(ValueError, match="min_lookahead_m"):
        PurePursuit(context(), min_lookahead_m=9.0)


@pytest.mark.parametrize(
    "make",
    [lambda c, **k: PurePursuit(c, **k), lambda c, **k: LqrController(c, **k)],
)
def test_stands_still_while_the_estimate_vouches_for_less_than_it_needs(make) -> None:
    path = SerpentinePlanner(context()).plan(straight_alleys(1, 40.0), (0, 3, 0), Mission((0,)))

    def at(sd_m: float) -> PoseEstimate:
        # An elongated covariance: the bound is on its larger axis (here y, 2 x the x SD).
        covariance = np.diag([(0.5 * sd_m) ** 2, sd_m**2, 0.01, 1e-4, 1e-4, 1e-4])
        return PoseEstimate(
            0.0, np.array([5.0, 3.0, 0.0]), quat_from_euler(0, 0, 0), covariance, "gnss"
        )

    controller = make(context())  # the default bound, 0.5 m
    controller.reset(path)
    for sd_m, moves in ((0.1, True), (0.51, False), (0.45, False), (0.39, True), (0.49, True)):
        command = controller.command(at(sd_m), 0.0)
        # Held above 0.5 m; still held between 0.4 and 0.5 m (hysteresis: 0.8 x the bound)
        # until it has come below 0.4 m; then it drives again up to the bound.
        assert (command.linear_mps > 0.05) == moves, sd_m
        assert controller.holding == (not moves), sd_m
        if not moves:
            assert command.angular_radps == 0.0
    nan = at(0.1)
    nan.covariance[0, 0] = np.nan
    assert controller.command(nan, 0.0).linear_mps == 0.0 and controller.holding
    # Without a bound it drives on whatever the estimate says.
    free = make(context(), max_position_sd_m=None)
    free.reset(path)
    assert free.command(at(5.0), 0.0).linear_mps > 0.05 and not free.holding
    with pytest.raises(ValueError, match="max_position_sd_m = 0"):
        make(context(), max_position_sd_m=0.0)
    with pytest.raises(ValueError, match=r"resume_fraction = 1\.5"):
        make(context(), resume_fraction=1.5)
