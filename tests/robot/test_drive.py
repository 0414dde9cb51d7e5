"""Twist-to-wheel mapping and limits (no physics)."""

from __future__ import annotations

import numpy as np
import pytest

from orchard_sim.config import RobotConfig
from orchard_sim.robot.drive import SkidSteerDrive, Twist


def settled(drive: SkidSteerDrive, twist: Twist, periods: int = 500) -> np.ndarray:
    for _ in range(periods):
        wheels = drive.command(twist)
    return wheels


def test_straight_command_drives_all_wheels_equally() -> None:
    wheels = settled(SkidSteerDrive(RobotConfig(), 0.02), Twist(1.0, 0.0))
    np.testing.assert_allclose(wheels, 1.0 / 0.165)


def test_rotation_drives_sides_opposite_with_the_effective_track() -> None:
    cfg = RobotConfig(skid_track_factor=2.0)
    wheels = settled(SkidSteerDrive(cfg, 0.02), Twist(0.0, 0.5))
    expected = 0.5 * 0.5 * 0.582 * 2.0 / 0.165
    np.testing.assert_allclose(wheels, [-expected, expected, -expected, expected])


def test_top_speed_and_yaw_rate_are_limited() -> None:
    drive = SkidSteerDrive(RobotConfig(max_angular_rate_radps=1.0), 0.02)
    settled(drive, Twist(5.0, 9.0))
    assert drive.current == Twist(1.5, 1.0)
    wheels = drive.wheel_speeds_radps(drive.current)
    # A turn at top speed slows the inner side, keeping the radius, never exceeding 1.5 m/s.
    assert np.max(np.abs(wheels)) * 0.165 == pytest.approx(1.5)
    left, right = wheels[0] * 0.165, wheels[1] * 0.165
    assert 0.5 * (left + right) / ((right - left) / (0.582 * 2.3)) == pytest.approx(1.5 / 1.0)


def test_acceleration_limits_ramp_the_command() -> None:
    drive = SkidSteerDrive(RobotConfig(max_accel_mps2=1.0, max_angular_accel_radps2=2.0), 0.02)
    speeds = [drive.limit(Twist(1.0, 1.0)) for _ in range(60)]
    assert speeds[0] == Twist(pytest.approx(0.02), pytest.approx(0.04))
    assert speeds[24].linear_mps == pytest.approx(0.5)
    assert speeds[59] == Twist(pytest.approx(1.0), pytest.approx(1.0))
    drive.reset()
    assert drive.current == Twist(0.0, 0.0)
