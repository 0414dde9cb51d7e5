"""Wheel encoders show skid-steer slip; sensor noise is deterministic and independent."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from nav_stack.odometry import integrate_wheel_odometry
from orchard_sim.config import Scenario
from orchard_sim.harness.run import simulate
from tests.sensors.stubs import drive_open_loop

REPO = Path(__file__).resolve().parents[2]


def odometry_run(commands):
    """Encoder messages and ground truth of an open-loop drive."""
    suite, truth = drive_open_loop({"wheel_odometry": {}}, commands)
    return suite.log.readings["wheel_odometry"], truth


def test_straight_odometry_matches_the_distance() -> None:
    messages, truth = odometry_run([(6.0, 1.0, 0.0)])
    path = integrate_wheel_odometry(messages, (-12.0, 3.0, 0.0))
    travelled = truth.position_m[-1, 0] - truth.position_m[0, 0]
    # 4096 ticks per turn: 0.25 mm per tick; slip under traction is small on flat ground.
    assert path[-1, 1] - path[0, 1] == pytest.approx(travelled, rel=0.01)
    assert abs(path[-1, 3]) < np.radians(1.0)


def test_turning_odometry_shows_the_skid_steer_slip() -> None:
    messages, truth = odometry_run([(1.0, 0.0, 0.0), (6.0, 0.0, 0.8)])
    path = integrate_wheel_odometry(messages)
    true_turn = truth.yaw_rad()[-1] - truth.yaw_rad()[0]
    odometry_turn = path[-1, 3] - path[0, 3]
    # The wheels turn as if for a track 2.3 x wider (the drive's skid factor): integrated with
    # the geometric track, odometry claims about twice the true rotation.
    assert true_turn == pytest.approx(0.8 * 6.0, rel=0.15)
    assert odometry_turn / true_turn > 1.8
    # Calibrating the track takes most of the error out.
    calibrated = integrate_wheel_odometry(messages, track_m=0.582 * 2.3)
    assert calibrated[-1, 3] - calibrated[0, 3] == pytest.approx(true_turn, rel=0.15)


def small(**sensors) -> Scenario:
    return Scenario.model_validate(
        {
            "seed": 7,
            "orchard": {"n_rows": 3, "trees_per_row": 4},
            "route": {"alleys": [0]},
            "sim": {"max_duration_s": 2.0},
            "sensors": sensors,
            "nav": {"localizer": "oracle"},  # drives at once, whatever the sensors
        }
    )


def test_same_seed_same_readings_and_sensors_do_not_disturb_each_other() -> None:
    a = simulate(small())
    b = simulate(small())
    c = simulate(small(lidar={"enabled": False}, gnss={"enabled": False}))
    imu = [
        np.array([s.specific_force_mps2 for s in r.sensor_log.readings["imu"]]) for r in (a, b, c)
    ]
    np.testing.assert_array_equal(imu[0], imu[1])
    # Without the LiDAR and GNSS, the IMU's noise is the same draw for draw.
    np.testing.assert_array_equal(imu[0], imu[2])
    scans = [r.sensor_log.readings["lidar"][-1].points_m for r in (a, b)]
    np.testing.assert_array_equal(scans[0], scans[1])
    fixes = [[f.latitude_deg for f in r.sensor_log.readings["gnss"]] for r in (a, b)]
    assert fixes[0] == fixes[1]


def test_nav_stack_imports_neither_mujoco_nor_the_simulator() -> None:
    for path in (REPO / "nav_stack").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                root = name.split(".")[0]
                assert root not in {"mujoco", "orchard_sim"}, f"{path} imports {name}"


def test_lidar_truth_travels_beside_the_scan_not_in_it() -> None:
    result = simulate(small(gnss={"enabled": False}))
    scans = result.sensor_log.readings["lidar"]
    labels = result.sensor_log.truth["lidar"]
    assert len(scans) == len(labels)
    for scan, label in zip(scans, labels, strict=True):
        assert len(label.category) == len(scan.range_m)
        assert not hasattr(scan, "category")
