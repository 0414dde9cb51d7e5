"""Undo a spinning LiDAR's motion distortion with the IMU's rotation and the wheels' speed."""

from __future__ import annotations

import numpy as np

from nav_stack.geometry import quat_to_matrix, skew
from nav_stack.messages import ImuSample, LidarScan


def scan_in_body(scan: LidarScan) -> np.ndarray:
    """The scan's points in base_link, through the LiDAR's extrinsics (not deskewed)."""
    rotation = quat_to_matrix(scan.extrinsics.quat_wxyz)
    return scan.points_m @ rotation.T + scan.extrinsics.translation_m


def deskew(
    scan: LidarScan,
    imu: list[ImuSample],
    forward_speed_mps: float,
    gyro_bias_radps: np.ndarray | None = None,
) -> np.ndarray:
    """The scan's points in base_link as it stood at the end of the sweep.

    Each point was taken in the sensor frame at its own firing time; the body's rotation
    from then to the sweep's end is the mean gyro rate (less ``gyro_bias_radps``) of the IMU
    samples over the sweep times the time difference, and its translation is the forward
    speed times it (constant velocity over 0.1 s).

    Args:
        scan: The sweep.
        imu: IMU samples (any; those within the sweep are used, else the latest).
        forward_speed_mps: Body forward speed during the sweep.
        gyro_bias_radps: Gyro bias to remove.

    Returns:
        (N, 3) points in base_link at ``scan.stamp_s + scan.sweep_duration_s``.
    """
    points = scan_in_body(scan)
    end = scan.stamp_s + scan.sweep_duration_s
    inside = [s for s in imu if scan.stamp_s - 0.01 <= s.stamp_s <= end + 0.01]
    chosen = inside or imu[-1:]
    rate = np.mean([s.angular_velocity_radps for s in chosen], axis=0) if chosen else np.zeros(3)
    if gyro_bias_radps is not None:
        rate = rate - gyro_bias_radps
    dt = scan.time_offset_s - scan.sweep_duration_s  # <= 0: before the end
    # Rotation of the body at the firing time relative to the end: exp([rate * dt]x), about
    # the one axis of the mean rate by the angle |rate| dt (Rodrigues' formula).
    speed = float(np.linalg.norm(rate))
    if speed <= 1e-12:
        rotated = points.copy()
    else:
        axis = rate / speed
        angle = speed * dt
        cos, sin = np.cos(angle), np.sin(angle)
        # Computed as (3, N) so each product runs along the points (an (N, 3) array times an
        # (N, 1) one loops over rows of three: ten times slower).
        p = points.T
        rotated = (
            p * cos + (skew(axis) @ p) * sin + np.outer(axis, axis @ p) * (1.0 - cos)
        ).T.copy()
    rotated[:, 0] += forward_speed_mps * dt
    return rotated
