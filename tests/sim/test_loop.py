"""The simulation loop: ground truth at the control rate, determinism, collisions."""

from __future__ import annotations

import numpy as np
import pytest

from orchard_sim.config import RobotConfig, Scenario
from orchard_sim.harness.run import simulate
from orchard_sim.robot.drive import SkidSteerDrive, Twist
from orchard_sim.sim.clock import SimClock
from orchard_sim.sim.loop import Simulation
from orchard_sim.sim.scheduler import Scheduler
from orchard_sim.world.build import build_model
from orchard_sim.world.layout import generate_layout
from tests.conftest import small_orchard

SMALL = {
    "orchard": {"n_rows": 3, "trees_per_row": 6},
    "route": {"alleys": [0, 1]},
    "sensors": {"lidar": {"enabled": False}, "gnss": {"enabled": False}},
    "nav": {"localizer": "oracle"},
}


def make_sim(layout, start, scheduler=None) -> Simulation:
    cfg = RobotConfig()
    clock = SimClock(0.002, 50.0)
    model = build_model(layout, cfg, start)
    return Simulation(
        model, clock, SkidSteerDrive(cfg, clock.control_period_s), layout.terrain, scheduler
    )


def test_truth_is_recorded_at_the_control_rate(small_layout) -> None:
    sim = make_sim(small_layout, (-5.0, 3.0, 0.0))
    sim.reset((-5.0, 3.0, 0.0))
    for _ in range(100):
        sim.step(Twist(0.8, 0.0))
    truth = sim.truth()
    assert len(truth) == 101
    np.testing.assert_allclose(np.diff(truth.time_s), 0.02)
    # Velocity is consistent with the positions (central differences, 1 mm/s).
    v_fd = np.gradient(truth.position_m[:, 0], truth.time_s)
    np.testing.assert_allclose(v_fd[60:-1], truth.linear_velocity_mps[60:-1, 0], atol=2e-3)
    assert truth.wheel_speeds_radps[-1] == pytest.approx(np.full(4, 0.8 / 0.165), rel=0.02)


def test_same_seed_same_numbers_bit_for_bit() -> None:
    rough = {**SMALL["orchard"], "terrain": {"roughness_m": 0.03}}
    scenario = Scenario.model_validate(
        {**SMALL, "orchard": rough, "seed": 3, "sensors": {}, "sim": {"max_duration_s": 15.0}}
    )
    a, b = simulate(scenario), simulate(scenario)
    np.testing.assert_array_equal(a.truth.position_m, b.truth.position_m)
    np.testing.assert_array_equal(a.truth.quat_wxyz, b.truth.quat_wxyz)
    for name in ("lidar", "imu", "gnss"):
        assert len(a.sensor_log.readings[name]) > 0
    np.testing.assert_array_equal(
        a.sensor_log.readings["lidar"][-1].points_m, b.sensor_log.readings["lidar"][-1].points_m
    )
    other = simulate(scenario.model_copy(update={"seed": 4}))
    assert not np.array_equal(other.truth.position_m[-1], a.truth.position_m[-1])


def test_route_is_completed_without_collisions_and_without_warnings() -> None:
    result = simulate(Scenario.model_validate(SMALL))
    assert result.metrics["route_completed"].value == 1.0
    assert result.metrics["collisions"].value == 0.0
    assert result.metrics["distance_driven_m"].value == pytest.approx(
        result.metrics["route_length_m"].value, rel=0.02
    )
    assert result.warnings == ()


def test_driving_into_a_trunk_is_one_collision() -> None:
    layout = generate_layout(small_orchard(position_jitter_m=0.0), np.random.default_rng(0))
    start = (-3.0, 0.0, 0.0)  # on row 0's line, facing its anchor post and first trunk
    sim = make_sim(layout, start)
    sim.reset(start)
    for _ in range(200):
        sim.step(Twist(0.5, 0.0))
    assert sim.collisions == 1
    assert sim.state.position_m[0] < -1.5 - 0.05 - 0.465 + 0.05


def test_scheduler_is_ticked_at_every_physics_step(small_layout) -> None:
    scheduler = Scheduler(0.002)
    stamps: list[float] = []
    scheduler.add("probe", 100.0, stamps.append)
    sim = make_sim(small_layout, (-5.0, 3.0, 0.0), scheduler)
    sim.reset((-5.0, 3.0, 0.0))
    for _ in range(50):
        sim.step(Twist(0.0, 0.0))
    assert len(stamps) == 100
    np.testing.assert_allclose(np.diff(stamps), 0.01)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_robot_is_at_rest_on_the_ground_when_the_clock_starts(seed: int) -> None:
    # Put down level 1 cm above rough ground, it drops and rocks onto its tyres: before the
    # settle, 2 deg/s of roll for the first 0.3 s and 0.2 m/s down, which an alignment at
    # the start took for gyro bias. Now the clock starts once it has come to rest.
    orchard = small_orchard(terrain={"roughness_m": 0.03})
    layout = generate_layout(orchard, np.random.default_rng(seed))
    sim = make_sim(layout, (-5.0, 3.0, 0.0))
    sim.reset((-5.0, 3.0, 0.0))
    assert 0.2 < sim.settle_s < 3.0  # it had to settle, and it did before the bound
    for _ in range(50):  # the first second, wheels held
        sim.step(Twist(0.0, 0.0))
    truth = sim.truth()
    assert truth.time_s[0] == 0.0
    # The mean turn rate an alignment would take for bias, and the largest speed: measured
    # below 0.005 deg/s and 1 mm/s on the shipped orchards.
    assert np.degrees(np.abs(truth.angular_velocity_radps.mean(axis=0))).max() < 0.02
    assert np.linalg.norm(truth.linear_velocity_mps, axis=1).max() < 2e-3


def test_a_run_that_drops_the_lidar_points_keeps_the_same_metrics() -> None:
    scenario = Scenario.model_validate(
        {**SMALL, "sensors": {}, "realism": {"profile": "field"}, "sim": {"max_duration_s": 8.0}}
    )
    kept, dropped = simulate(scenario), simulate(scenario, keep_lidar_points=False)
    scans_kept, scans_dropped = (
        kept.sensor_log.readings["lidar"],
        dropped.sensor_log.readings["lidar"],
    )
    assert len(scans_dropped) == len(scans_kept) >= 70
    assert all(len(s.range_m) == len(s.points_m) == 0 for s in scans_dropped)
    assert dropped.sensor_log.lidar_returns == [len(s.range_m) for s in scans_kept]
    np.testing.assert_array_equal(
        scans_dropped[0].extrinsics.translation_m, scans_kept[0].extrinsics.translation_m
    )
    for key, metric in kept.metrics.items():
        if key != "rtf" and metric.unit != "ms":  # wall times are not results
            np.testing.assert_array_equal(metric.value, dropped.metrics[key].value, err_msg=key)
    assert kept.metrics["lidar_points_per_scan"].value > 1000
