"""Stamped messages: what a real robot's sensors give its navigation stack.

All stamps are seconds of the robot's clock (the simulation time). Frames: world ENU for
positions of the map, REP-103 body frame (x forward, y left, z up) for the robot, and each
sensor's own frame as documented per message. Quaternions are (w, x, y, z) and say so.

Arrays inside frozen dataclasses are not copied; treat them as read-only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from nav_stack.geometry import yaw_of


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
        extrinsics: Pose of the LiDAR on the robot (its calibration).
        intensity: (N,) uint8 calibrated reflectivity (0-255, as Velodyne drivers give it),
            or None when the sensor model gives none.
    """

    stamp_s: float
    sweep_duration_s: float
    points_m: np.ndarray
    range_m: np.ndarray
    ring: np.ndarray
    azimuth_rad: np.ndarray
    time_offset_s: np.ndarray
    extrinsics: Extrinsics
    intensity: np.ndarray | None = None


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels (OpenCV convention: pixel centres at integers).

    ``distortion`` is OpenCV's (k1, k2, p1, p2, k3) Brown-Conrady lens model; all zero for an
    ideal pinhole.
    """

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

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
        intrinsics: The robot's calibration of the camera (pinhole and lens distortion).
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

    @property
    def metres_per_tick(self) -> float:
        """Distance a wheel rolls per count (nominal radius)."""
        return 2.0 * np.pi * self.wheel_radius_m / self.ticks_per_revolution

    def travel_m_since(self, previous: WheelOdometry) -> np.ndarray:
        """Distance (4,) each wheel rolled since ``previous``, in metres (forward positive)."""
        return (np.asarray(self.ticks) - np.asarray(previous.ticks)) * self.metres_per_tick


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


@dataclass(frozen=True)
class PoseEstimate:
    """A localizer's belief about base_link, in the map frame (world ENU of the survey).

    Attributes:
        stamp_s: Time the estimate refers to.
        position_m: (3,) base_link origin.
        quat_wxyz: (4,) rotation from base_link to the map frame.
        covariance: (6, 6) over x, y, z, roll, pitch, yaw (m², rad²); the rotation block is
            about the body axes for small angles.
        mode: What the estimate rests on, e.g. ``rtk``, ``gnss``, ``lidar``,
            ``dead_reckoning``, ``lost`` (the localizer documents its modes).
        linear_velocity_mps: (3,) velocity in the map frame (zeros when not estimated).
    """

    stamp_s: float
    position_m: np.ndarray
    quat_wxyz: np.ndarray
    covariance: np.ndarray
    mode: str
    linear_velocity_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def yaw_rad(self) -> float:
        """Heading of the body x axis, counter-clockwise from east."""
        return yaw_of(self.quat_wxyz)


@dataclass(frozen=True)
class TwistCommand:
    """A velocity command for base_link (REP-103 body frame).

    Attributes:
        stamp_s: Time the command was issued.
        linear_mps: Forward speed.
        angular_radps: Yaw rate, counter-clockwise positive.
    """

    stamp_s: float
    linear_mps: float
    angular_radps: float


@dataclass(frozen=True)
class ObstacleTrack:
    """An obstacle the robot perceives (``nav_stack.perception.obstacles``), map frame.

    Attributes:
        track_id: Stable over the scans it is tracked in.
        stamp_s: Time the track is predicted to.
        position_m: (2,) x, y of its centre.
        velocity_mps: (2,) estimated velocity (about zero for a standing obstacle).
        radius_m: Horizontal radius of the points seen of it (about its centre).
        top_m: Highest point seen, above the ground.
        scans: Scans it was seen in.
        last_seen_s: When it was last seen.
        outline_xy_m: (M, 2) points seen of it (a standing one: over its last scans), x, y.
    """

    track_id: int
    stamp_s: float
    position_m: np.ndarray
    velocity_mps: np.ndarray
    radius_m: float
    top_m: float
    scans: int
    last_seen_s: float
    outline_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True)
class LocalPlan:
    """What a local planner asks of the path follower this control period.

    Attributes:
        path: The path to follow (the global path, or it with a detour from where the robot
            is); a new object whenever it changes, and the controller is reset on it.
        speed_limit_mps: The fastest the robot may drive now (0: stop and wait).
        state: ``clear``, ``detour`` or ``wait`` (what the planner is doing, for logs).
        obstacles: The tracks it planned around.
    """

    path: Any
    speed_limit_mps: float
    state: str
    obstacles: tuple[ObstacleTrack, ...] = ()


@dataclass(frozen=True)
class GroundTruthPose:
    """The true pose of base_link: **not a sensor reading**.

    The simulator delivers it only to localizers that declare ``uses_ground_truth = True``
    (the ``oracle``), which exist to score planners and controllers alone. No real robot has
    it, and no other component ever receives it.
    """

    stamp_s: float
    position_m: np.ndarray
    quat_wxyz: np.ndarray
    linear_velocity_mps: np.ndarray


@dataclass(frozen=True)
class NavContext:
    """What the robot knows about itself and its site before it moves (its configuration).

    Attributes:
        geodetic_origin: (latitude_deg, longitude_deg, height_m) of the map frame's origin:
            GNSS fixes are converted to the map frame with it.
        magnetic_field_enu_t: The site's geomagnetic field in the map frame (from a field
            model such as the WMM, as a real robot would take it).
        gnss_antenna: Pose of the GNSS antenna phase centre on the robot.
        imu: Pose of the IMU on the robot.
        cruise_speed_mps: Speed along the alleys asked for by the mission.
        turn_speed_mps: Speed in headland turns.
        max_speed_mps: The robot's top speed.
        max_angular_rate_radps: Yaw-rate limit.
        max_accel_mps2: Linear acceleration limit.
        tag_map: Surveyed AprilTags, when the orchard has them.
        footprint_length_m, footprint_width_m: The chassis outline (Scout 2.0 spec sheet:
            930 x 699 mm), for keeping clear of obstacles.
    """

    geodetic_origin: tuple[float, float, float]
    magnetic_field_enu_t: np.ndarray
    gnss_antenna: Extrinsics
    imu: Extrinsics
    cruise_speed_mps: float = 1.0
    turn_speed_mps: float = 0.5
    max_speed_mps: float = 1.5
    max_angular_rate_radps: float = 1.5
    max_accel_mps2: float = 1.0
    tag_map: TagMap | None = None
    footprint_length_m: float = 0.93
    footprint_width_m: float = 0.70


@dataclass(frozen=True)
class Mission:
    """What the robot is asked to do.

    Attributes:
        alleys: Alleys to cover in order (serpentine coverage), U-turning between them.
        goal_xy_m: A point to drive to instead (point-to-point), map frame; None for coverage.
    """

    alleys: tuple[int, ...] = ()
    goal_xy_m: tuple[float, float] | None = None


SensorMessage = ImuSample | GnssFix | LidarScan | CameraFrame | WheelOdometry
"""Everything a sensor can deliver to the navigation stack."""
