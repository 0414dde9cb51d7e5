"""The closed loop: the nav stack drives the Scout from sensor data alone and is scored."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from orchard_sim.config import Scenario
from orchard_sim.harness.run import simulate

ORCHARD = {"n_rows": 3, "trees_per_row": 8, "missing_tree_probability": 0.0}
NO_LIDAR = {"lidar": {"enabled": False}}


def scenario(seed: int = 0, **sections) -> Scenario:
    data = {
        "seed": seed,
        "orchard": ORCHARD,
        "robot": {"speed_mps": 1.0},
        "route": {"alleys": [0, 1]},
        "sensors": NO_LIDAR,
        "sim": {"max_duration_s": 120.0},
    }
    data.update(sections)
    return Scenario.model_validate(data)


@pytest.mark.parametrize("controller", ["pure_pursuit", "lqr"])
def test_oracle_and_controller_complete_the_serpentine_within_5_cm(controller: str) -> None:
    result = simulate(scenario(nav={"localizer": "oracle", "controller": controller}))
    m = result.metrics
    assert m["completion"].value == pytest.approx(1.0)
    assert m["route_completed"].value == 1.0
    assert m["collisions"].value == 0
    assert m["tracking_lateral_mean"].value < 0.05
    assert m["tracking_lateral_max"].value < 0.25
    assert m["min_clearance"].value > 1.0
    assert m["loc_ate_rmse"].value == pytest.approx(0.0, abs=1e-9)
    assert m["loc_mode_oracle_fraction"].value == 1.0


def open_sky(seed: int) -> Scenario:
    # Canopy off: the leaves let every ray through; trunks and posts still stand.
    return scenario(seed, orchard={**ORCHARD, "canopy": {"porosity": 1.0}})


def dense_canopy(seed: int) -> Scenario:
    canopy = {"clusters_per_m": 5.0, "cluster_radius_m": 0.4, "porosity": 0.15}
    return scenario(seed, orchard={**ORCHARD, "canopy": canopy, "tree": {"height_m": 3.5}})


@pytest.fixture(scope="module")
def ekf_runs():
    seeds = (0, 1, 2)
    return {
        "open": [simulate(open_sky(s)).metrics for s in seeds],
        "dense": [simulate(dense_canopy(s)).metrics for s in seeds],
    }


def test_gnss_ins_ekf_in_open_sky_is_within_3_cm_laterally(ekf_runs) -> None:
    for m in ekf_runs["open"]:
        assert m["completion"].value == pytest.approx(1.0)
        assert m["loc_lateral_mean"].value < 0.03
        assert m["loc_heading_mean"].value < 1.0
        # Fixes still drop now and then (fix_loss_rate_per_s) and take seconds to come back:
        # the receiver was RTK fixed 58-92 % of these runs (seeds 0-2), and the filter is in
        # rtk whenever it is (measured: within 1.5 points of the receiver's fraction).
        assert m["gnss_fixed_fraction"].value > 0.5
        assert m["loc_mode_rtk_fraction"].value > m["gnss_fixed_fraction"].value - 0.05
        assert m["distance_accuracy"].value > 98.0


def test_under_dense_canopy_the_ekf_leaves_rtk_and_its_error_grows(ekf_runs) -> None:
    for open_m, dense_m in zip(ekf_runs["open"], ekf_runs["dense"], strict=True):
        assert dense_m["loc_mode_rtk_fraction"].value < open_m["loc_mode_rtk_fraction"].value
        assert dense_m["loc_ate_rmse"].value > open_m["loc_ate_rmse"].value
        assert dense_m["gnss_fixed_fraction"].value < open_m["gnss_fixed_fraction"].value
    mean = {k: np.mean([m["loc_ate_rmse"].value for m in v]) for k, v in ekf_runs.items()}
    assert mean["dense"] > 2.0 * mean["open"]
    # In rtk 14-38 % of the time under the canopy against 58-90 % in the open (seeds 0-2;
    # each seed's own sky: seed 1's open run lost its fix for 40 % of the run).
    rtk = {k: np.mean([m["loc_mode_rtk_fraction"].value for m in v]) for k, v in ekf_runs.items()}
    assert rtk["dense"] < rtk["open"] - 0.3


def test_the_ekf_states_a_covariance_its_errors_respect(ekf_runs) -> None:
    # NEES of the horizontal position: 2 when the stated covariance is right. These runs are
    # ideal (white RTK errors), so the consider terms meant for the field over-cover: what is
    # held here is that the filter is never over-confident, in the open or under the canopy.
    for m in ekf_runs["open"] + ekf_runs["dense"]:
        assert m["loc_nees"].value < 4.0
        assert m["loc_misleading_fraction"].value < 0.01


def test_same_scenario_same_estimate() -> None:
    short = scenario(4, sim={"max_duration_s": 8.0})
    a, b = simulate(short), simulate(short)
    np.testing.assert_array_equal(a.estimate.position_m, b.estimate.position_m)
    assert len(a.estimate) > 100


def test_a_command_acts_from_its_ready_time_and_the_newest_due_one_wins() -> None:
    from orchard_sim.harness.closed_loop import CommandQueue
    from orchard_sim.robot.drive import Twist

    queue = CommandQueue()
    assert queue.due(0.0) == Twist(0.0, 0.0)  # nothing yet: standing
    queue.push(0.05, Twist(1.0, 0.0))  # slow to compute
    queue.push(0.03, Twist(0.5, 0.0))  # computed later but faster
    assert queue.due(0.02) == Twist(0.0, 0.0)  # neither is ready: the last command holds
    assert queue.due(0.04) == Twist(0.5, 0.0)  # the newer one overtakes the slow one
    assert queue.due(0.06) == Twist(0.5, 0.0)  # and the slow one is gone, not applied late


def first_motion_s(result) -> float:
    speed = np.linalg.norm(result.truth.linear_velocity_mps[:, :2], axis=1)
    assert speed.max() > 0.05, "the robot never moved"
    return float(result.truth.time_s[np.argmax(speed > 0.05)])


def test_measured_compute_time_delays_the_commands_in_simulated_time(monkeypatch) -> None:
    import orchard_sim.harness.closed_loop as closed_loop

    short = {"localizer": "oracle"}
    at_once = simulate(scenario(0, nav=short, sim={"max_duration_s": 10.0}))
    # A wall clock that ticks 1 ms per reading: each timed piece of nav work (a message to
    # the localizer, its estimate, planning and control) takes 1 ms, a period's >= 2 ms; on a
    # computer 100 times slower than that, >= 0.2 s.
    ticks = itertools.count(0.0, 1e-3)
    monkeypatch.setattr(closed_loop, "wall_clock", lambda: next(ticks))
    slow = {"max_duration_s": 10.0, "compute_delay": "measured", "compute_time_scale": 100.0}
    delayed = simulate(scenario(0, nav=short, sim=slow))
    assert first_motion_s(at_once) < 0.5
    assert first_motion_s(delayed) - first_motion_s(at_once) == pytest.approx(0.2, abs=0.021)
