"""Stamped messages: what a real robot's sensors give its navigation stack.

All stamps are seconds of the robot's clock (the simulation time). Frames: world ENU for
positions of the map, REP-103 body frame (x forward, y left, z up) for the robot, and each
sensor's own frame as documented per message. Quaternions are (w, x, y, z) and say so.

Arrays inside frozen dataclasses are not copied; treat them as read-only.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np


@dataclass(frozen=True)
class Extrinsics:
    """Pose of a sensor in the body frame (the robot's calibration, known to the nav stack).

    Attributes:
        translation_m: (3,) sensor origin in base_link.
        quat_wxyz: (4,) rotation from the sensor frame to base_link.
    """

    translation_m: np.ndarray
    quat_wxyz: np.ndarray


@dataclass(frozen=True)
class ImuSample:
    """One IMU sample in the IMU frame (aligned with base_link on the Scout).

    Attributes:
        stamp_s: Sample time.
        specific_force_mps2: (3,) accelerometer reading: acceleration minus gravity
            (reads about +9.81 on z at rest).
        angular_velocity_radps: (3,) gyroscope reading.
        magnetic_field_t: (3,) magnetometer reading, tesla.
    """

    stamp_s: float
    specific_force_mps2: np.ndarray
    angular_velocity_radps: np.ndarray
    magnetic_field_t: np.ndarray


class FixQuality(IntEnum):
    """GNSS fix quality as NMEA GGA reports it."""

    NONE = 0
    SINGLE = 1
    DGPS = 2
    RTK_FIXED = 4
    RTK_FLOAT = 5


@dataclass(frozen=True)
class GnssFix:
    """A receiver's position solution for its antenna.

    Attributes:
        stamp_s: Time of the solution.
        latitude_deg, longitude_deg: WGS-84 geodetic.
        height_m: Ellipsoidal height (WGS-84).
        quality: Fix quality; the position is meaningless when ``NONE``.
        satellites_used: Satellites in the solution.
        sigma_enu_m: (3,) standard deviations the receiver reports (east, north, up).
    """

    stamp_s: float
    latitude_deg: float
    longitude_deg: float
    height_m: float
    quality: FixQuality
    satellites_used: int
    sigma_enu_m: np.ndarray


@dataclass(frozen=True)
class LidarScan:
    """One sweep of a spinning multi-beam LiDAR, in the sensor frame at each point's firing.

    The sweep lasts ``sweep_duration_s``; each point is expressed in the sensor frame at its own
    firing time (``stamp_s + time_offset_s``), so a moving robot sees a distorted scan that
    must be deskewed, as on the real robot.

    Attributes:
        stamp_s: Time the sweep started.
        sweep_duration_s: Duration of the sweep.
        points_m: (N, 3) x, y, z of the returns.
        range_m: (N,) measured range.
        ring: (N,) laser index, 0 = lowest beam.
        azimuth_rad: (N,) azimuth of the firing, counter-clockwise from the sensor's x axis.
        time_offset_s: (N,) firing time after ``stamp_s``.
        extrinsics: Pose of the LiDAR on the robot.
    """

    stamp_s: float
    sweep_duration_s: float
    points_m: np.ndarray
    range_m: np.ndarray
    ring: np.ndarray
    azimuth_rad: np.ndarray
    time_offset_s: np.ndarray
    extrinsics: Extrinsics


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels (OpenCV convention: pixel centres at integers)."""

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float

    def matrix(self) -> np.ndarray:
        """The 3 x 3 camera matrix K."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )


@dataclass(frozen=True)
class CameraFrame:
    """An RGB image from a calibrated camera.

    The optical frame is OpenCV's: x right, y down, z forward. ``extrinsics`` gives it in the
    body frame.

    Attributes:
        stamp_s: Exposure time.
        image_rgb: (H, W, 3) uint8.
        intrinsics: Pinhole model, no distortion.
        extrinsics: Pose of the optical frame on the robot.
    """

    stamp_s: float
    image_rgb: np.ndarray
    intrinsics: CameraIntrinsics
    extrinsics: Extrinsics


@dataclass(frozen=True)
class WheelOdometry:
    """Cumulative encoder counts of the four wheels.

    Attributes:
        stamp_s: Sample time.
        ticks: (4,) int64 counts since power-on: front-left, front-right, rear-left,
            rear-right; positive when rolling forward.
        ticks_per_revolution: Encoder resolution at the wheel.
        wheel_radius_m: Nominal wheel radius.
        track_m: Nominal (geometric) distance between left and right wheels.
    """

    stamp_s: float
    ticks: np.ndarray
    ticks_per_revolution: int
    wheel_radius_m: float
    track_m: float


@dataclass(frozen=True)
class TagMap:
    """Surveyed AprilTags: the poses a surveyor measured (with survey error), never the truth.

    Attributes:
        family: Tag family, e.g. ``tag36h11``.
        size_m: Edge of the black square.
        tag_id: (N,) ids.
        centre_xyz_m: (N, 3) world ENU centres.
        normal_xy: (N, 2) horizontal unit normals (the tags stand vertical).
    """

    family: str
    size_m: float
    tag_id: np.ndarray
    centre_xyz_m: np.ndarray
    normal_xy: np.ndarray
