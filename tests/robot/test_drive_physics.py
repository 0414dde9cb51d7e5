"""The Scout in MuJoCo against hand-computed answers, on open flat ground."""

from __future__ import annotations

import numpy as np
import pytest

from orchard_sim.config import RobotConfig
from orchard_sim.robot.drive import SkidSteerDrive, Twist
from orchard_sim.sim.clock import SimClock
from orchard_sim.sim.loop import Simulation
from orchard_sim.sim.truth import GroundTruth
from orchard_sim.world.build import build_model
from orchard_sim.world.layout import generate_layout
from tests.conftest import small_orchard

START = (-14.0, 3.0, 0.0)  # in the headland, facing down alley 0 (rows at y = 0, 6, 12)


@pytest.fixture(scope="module")
def sim() -> Simulation:
    layout = generate_layout(small_orchard(headland_width_m=14.0), np.random.default_rng(0))
    cfg = RobotConfig()
    model = build_model(layout, cfg, START)
    clock = SimClock(0.002, 50.0)
    return Simulation(model, clock, SkidSteerDrive(cfg, clock.control_period_s), layout.terrain)


def drive(sim: Simulation, twist: Twist, seconds: float) -> GroundTruth:
    sim.reset(START)
    for _ in range(round(seconds * 50)):
        sim.step(twist)
    return sim.truth()


@pytest.mark.parametrize("speed", [0.5, 1.0, 1.5])
def test_straight_drive_covers_v_times_t(sim: Simulation, speed: float) -> None:
    seconds = 8.0
    truth = drive(sim, Twist(speed, 0.0), seconds)
    # The command ramps at 1 m/s^2, so the ideal distance is v t - v^2 / (2 a).
    expected = speed * seconds - speed**2 / 2.0
    travelled = truth.position_m[-1, 0] - truth.position_m[0, 0]
    # 2 %: wheel-servo lag and tyre slip under traction could cost up to ~1 %; measured
    # within 0.04 % (the velocity servo holds the wheels at speed, slip is small).
    assert travelled == pytest.approx(expected, rel=0.02)
    assert abs(truth.position_m[-1, 1] - START[1]) < 0.02
    assert sim.collisions == 0
    assert abs(truth.yaw_rad()[-1]) < np.radians(0.5)


def test_top_speed_is_respected(sim: Simulation) -> None:
    truth = drive(sim, Twist(3.0, 0.0), 5.0)
    speed = np.linalg.norm(truth.linear_velocity_mps[:, :2], axis=1)
    assert speed.max() <= 1.5 * 1.02
    assert speed[-50:].mean() == pytest.approx(1.5, rel=0.02)


@pytest.mark.parametrize("yaw_rate", [-1.0, 0.5, 1.0])
def test_rotation_command_turns_in_place(sim: Simulation, yaw_rate: float) -> None:
    truth = drive(sim, Twist(0.0, yaw_rate), 6.0)
    drift = np.linalg.norm(truth.position_m[:, :2] - START[:2], axis=1).max()
    assert drift < 0.05
    yaw = truth.yaw_rad()
    achieved = (yaw[-1] - yaw[100]) / (truth.time_s[-1] - truth.time_s[100])
    # The skid-track factor (2.3) is calibrated so that the achieved yaw rate is the command
    # within 10 % on flat ground (measured 1.03-1.06 x).
    assert achieved == pytest.approx(yaw_rate, rel=0.1)


def test_arc_command_follows_a_circle(sim: Simulation) -> None:
    v, w = 0.6, 0.3
    truth = drive(sim, Twist(v, w), 12.0)
    xy = truth.position_m[150:, :2]
    # Fit a circle (algebraic least squares) to the steady part of the arc.
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    b = (xy**2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(a, b, rcond=None)[0]
    radius = np.sqrt(c + cx**2 + cy**2)
    assert np.std(np.linalg.norm(xy - [cx, cy], axis=1)) < 0.02
    # Commanded radius v / w = 2 m; the yaw-rate calibration holds it within 15 %.
    assert radius == pytest.approx(v / w, rel=0.15)
