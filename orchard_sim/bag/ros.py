"""The nav stack's messages as ROS 2 messages and back (``rosbags`` types, no ROS install).

One home for the mapping, used by the bag writer and by replay, so the two cannot drift:

- :class:`~nav_stack.messages.LidarScan` <-> ``sensor_msgs/PointCloud2`` with the fields a
  Velodyne driver publishes (``x``, ``y``, ``z``, ``intensity`` where the sensor models it,
  ``ring`` uint16, ``time`` seconds after the header stamp, the sweep's start), unorganised
  (height 1) and dense. Replay also reads Ouster's ``t`` (uint32 ns) and any numeric types.
- :class:`~nav_stack.messages.ImuSample` <-> ``sensor_msgs/Imu`` (no orientation: element
  0 of its covariance -1, as REP-145 asks) + ``sensor_msgs/MagneticField`` at the same stamp.
- :class:`~nav_stack.messages.GnssFix` <-> ``sensor_msgs/NavSatFix`` (status as
  nmea_navsat_driver maps GGA quality: RTK fixed and float ``GBAS_FIX``, DGPS ``SBAS_FIX``,
  single ``FIX``, none ``NO_FIX``; covariance diagonal from the reported SDs, ENU) + the GGA
  sentence as ``nmea_msgs/Sentence``, which keeps the quality and satellites NavSatFix drops.
- :class:`~nav_stack.messages.CameraFrame` <-> ``sensor_msgs/Image`` (rgb8) +
  ``sensor_msgs/CameraInfo`` (plumb_bob: OpenCV's k1, k2, p1, p2, k3).
- :class:`~nav_stack.messages.WheelOdometry` <-> ``sensor_msgs/JointState`` (each wheel's
  angle, ticks x 2 pi / counts per revolution).

Quaternions: the nav stack's are (w, x, y, z), ROS's (x, y, z, w). Stamps: ROS time is whole
nanoseconds, so a stamp comes back within 0.5 ns of the nav stack's, and bit for bit when the
run stamped in whole nanoseconds (``sim.stamps_in_whole_ns``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from nav_stack.geometry import quat_to_matrix, unit_quat
from nav_stack.messages import (
    CameraFrame,
    CameraIntrinsics,
    Extrinsics,
    FixQuality,
    GnssFix,
    ImuSample,
    LidarScan,
    WheelOdometry,
)

NMEA_SENTENCE = "nmea_msgs/msg/Sentence"
_NMEA_SENTENCE_MSG = "std_msgs/Header header\nstring sentence\n"


def _typestore() -> Any:
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(_NMEA_SENTENCE_MSG, NMEA_SENTENCE))
    return store


TYPESTORE = _typestore()
"""ROS 2 Jazzy's standard messages plus ``nmea_msgs/msg/Sentence``."""

T = TYPESTORE.types

MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
SENSOR_FRAMES = {
    "lidar": "lidar_link",
    "imu": "imu_link",
    "gnss_antenna": "gnss_link",
    "camera": "camera_optical_frame",
}
"""Frame of each sensor's mount (children of ``base_link`` in ``/tf_static``)."""
TRUTH_PREFIX = "ground_truth/"
"""Namespace of the true frames: ``ground_truth/base_link`` and its true sensor mounts."""

WHEEL_JOINTS = ("front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel")
"""Joint names of the Scout's wheels, in the order of ``WheelOdometry.ticks``."""

_FIX_STATUS = {
    FixQuality.NONE: -1,
    FixQuality.SINGLE: 0,
    FixQuality.DGPS: 1,
    FixQuality.RTK_FIXED: 2,
    FixQuality.RTK_FLOAT: 2,
}
"""GGA quality -> NavSatStatus.status, as nmea_navsat_driver maps it."""


class RosConversionError(ValueError):
    """A ROS message the nav stack's messages cannot be made from (one line)."""


# -- time and frames -------------------------------------------------------------------------


def ros_time(stamp_s: float) -> Any:
    """``builtin_interfaces/Time`` of a stamp, to the nearest nanosecond."""
    ns = round(stamp_s * 1e9)
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds(time: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time``.

    Its nanoseconds / 1e9: a stamp rounded to whole nanoseconds (``sim.stamps_in_whole_ns``)
    comes back bit for bit.
    """
    return time_ns(time) / 1e9


def time_ns(time: Any) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time``."""
    return int(time.sec) * 1_000_000_000 + int(time.nanosec)


def header(stamp_s: float, frame_id: str) -> Any:
    """``std_msgs/Header``."""
    return T["std_msgs/msg/Header"](stamp=ros_time(stamp_s), frame_id=frame_id)


def vector3(v: np.ndarray) -> Any:
    """``geometry_msgs/Vector3`` of (3,)."""
    return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def quaternion(q_wxyz: np.ndarray) -> Any:
    """``geometry_msgs/Quaternion`` of (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    return T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def quat_wxyz(q: Any) -> np.ndarray:
    """(w, x, y, z) of a ``geometry_msgs/Quaternion``."""
    return np.array([q.w, q.x, q.y, q.z])


def xyz(v: Any) -> np.ndarray:
    """(3,) of a ``geometry_msgs/Vector3`` or ``Point``."""
    return np.array([v.x, v.y, v.z])


def transform(stamp_s: float, parent: str, child: str, pose: Extrinsics) -> Any:
    """``geometry_msgs/TransformStamped``: ``child``'s pose in ``parent``."""
    return T["geometry_msgs/msg/TransformStamped"](
        header=header(stamp_s, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=vector3(np.asarray(pose.translation_m)),
            rotation=quaternion(np.asarray(pose.quat_wxyz)),
        ),
    )


def extrinsics_of(tf: Any) -> Extrinsics:
    """The pose a ``geometry_msgs/TransformStamped`` gives its child in its parent."""
    return Extrinsics(xyz(tf.transform.translation), quat_wxyz(tf.transform.rotation))


# -- odometry --------------------------------------------------------------------------------


def odometry(
    stamp_s: float,
    child_frame: str,
    position_m: np.ndarray,
    q_wxyz: np.ndarray,
    velocity_world_mps: np.ndarray,
    angular_velocity_body_radps: np.ndarray | None = None,
    covariance: np.ndarray | None = None,
) -> Any:
    """``nav_msgs/Odometry`` in the map frame; the twist in the child (body) frame, as ROS has it.

    ``covariance``: (6, 6) over x, y, z and the rotation about x, y, z (ROS's order).
    """
    rotation = quat_to_matrix(unit_quat(q_wxyz))
    twist_cov = np.zeros(36)
    pose_cov = np.zeros(36) if covariance is None else np.asarray(covariance, float).reshape(36)
    angular = np.zeros(3) if angular_velocity_body_radps is None else angular_velocity_body_radps
    return T["nav_msgs/msg/Odometry"](
        header=header(stamp_s, MAP_FRAME),
        child_frame_id=child_frame,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](
                    x=float(position_m[0]), y=float(position_m[1]), z=float(position_m[2])
                ),
                orientation=quaternion(q_wxyz),
            ),
            covariance=pose_cov,
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=vector3(rotation.T @ np.asarray(velocity_world_mps, float)),
                angular=vector3(np.asarray(angular, float)),
            ),
            covariance=twist_cov,
        ),
    )


# -- IMU -------------------------------------------------------------------------------------


def imu_messages(sample: ImuSample, frame_id: str) -> tuple[Any, Any]:
    """``sensor_msgs/Imu`` and ``sensor_msgs/MagneticField`` of one sample."""
    head = header(sample.stamp_s, frame_id)
    no_orientation = np.zeros(9)
    no_orientation[0] = -1.0  # REP-145: this IMU gives no orientation
    imu = T["sensor_msgs/msg/Imu"](
        header=head,
        orientation=quaternion(np.array([1.0, 0.0, 0.0, 0.0])),
        orientation_covariance=no_orientation,
        angular_velocity=vector3(sample.angular_velocity_radps),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vector3(sample.specific_force_mps2),
        linear_acceleration_covariance=np.zeros(9),
    )
    magnetic = T["sensor_msgs/msg/MagneticField"](
        header=head,
        magnetic_field=vector3(sample.magnetic_field_t),
        magnetic_field_covariance=np.zeros(9),
    )
    return imu, magnetic


def imu_sample(imu: Any, magnetic: Any | None) -> ImuSample:
    """The sample of an ``Imu`` and the ``MagneticField`` of its stamp (NaN field without)."""
    field = np.full(3, np.nan) if magnetic is None else xyz(magnetic.magnetic_field)
    return ImuSample(
        seconds(imu.header.stamp),
        xyz(imu.linear_acceleration),
        xyz(imu.angular_velocity),
        field,
    )


# -- GNSS ------------------------------------------------------------------------------------


def _nmea_checksum(body: str) -> str:
    value = 0
    for char in body:
        value ^= ord(char)
    return f"{value:02X}"


def _nmea_angle(degrees: float, width: int) -> str:
    whole = int(abs(degrees))
    minutes = (abs(degrees) - whole) * 60.0
    return f"{whole:0{width}d}{minutes:011.8f}"


def gga_sentence(fix: GnssFix) -> str:
    """The receiver's ``$GPGGA`` for a fix: UTC as seconds of the day of its stamp.

    The geoid separation is written as 0 and the altitude is the ellipsoidal height (the
    receiver model has no geoid). Latitude and longitude carry 8 decimals of a minute.
    """
    stamp = fix.stamp_s % 86400.0
    hours, rest = divmod(stamp, 3600.0)
    minutes, secs = divmod(rest, 60.0)
    utc = f"{int(hours):02d}{int(minutes):02d}{secs:05.2f}"
    quality = int(fix.quality)
    if fix.quality == FixQuality.NONE:
        position = ",,,"
        altitude = ","
    else:
        position = (
            f"{_nmea_angle(fix.latitude_deg, 2)},{'N' if fix.latitude_deg >= 0 else 'S'},"
            f"{_nmea_angle(fix.longitude_deg, 3)},{'E' if fix.longitude_deg >= 0 else 'W'}"
        )
        altitude = f"{fix.height_m:.4f},M"
    # HDOP is not modelled: the horizontal SD stands in for it (empty when there is none).
    sigma_h = float(np.hypot(fix.sigma_enu_m[0], fix.sigma_enu_m[1]))
    hdop = f"{sigma_h:.2f}" if np.isfinite(sigma_h) and fix.quality != FixQuality.NONE else ""
    body = f"GPGGA,{utc},{position},{quality},{fix.satellites_used:02d},{hdop},{altitude},0.0,M,,"
    return f"${body}*{_nmea_checksum(body)}"


def parse_gga(sentence: str) -> tuple[FixQuality, int]:
    """Fix quality and satellites used of a GGA sentence.

    Raises:
        RosConversionError: If it is not a GGA sentence with a valid checksum.
    """
    text = sentence.strip()
    if not text.startswith("$") or "*" not in text:
        raise RosConversionError(f"not an NMEA sentence: {text[:40]!r}")
    body, checksum = text[1:].rsplit("*", 1)
    if _nmea_checksum(body) != checksum.upper():
        raise RosConversionError(f"NMEA checksum {checksum!r} does not match {text[:40]!r}")
    parts = body.split(",")
    if not parts[0].endswith("GGA") or len(parts) < 8:
        raise RosConversionError(f"not a GGA sentence: {text[:40]!r}")
    try:
        quality = FixQuality(int(parts[6] or 0))
        satellites = int(parts[7] or 0)
    except ValueError:
        raise RosConversionError(f"GGA quality or satellites unreadable: {text[:40]!r}") from None
    return quality, satellites


def gnss_messages(fix: GnssFix, frame_id: str) -> tuple[Any, Any]:
    """``sensor_msgs/NavSatFix`` and its ``nmea_msgs/Sentence`` (GGA) of one fix."""
    head = header(fix.stamp_s, frame_id)
    status = T["sensor_msgs/msg/NavSatStatus"](status=_FIX_STATUS[fix.quality], service=1)
    covariance = np.zeros(9)
    covariance[[0, 4, 8]] = np.asarray(fix.sigma_enu_m, float) ** 2
    navsat = T["sensor_msgs/msg/NavSatFix"](
        header=head,
        status=status,
        latitude=float(fix.latitude_deg),
        longitude=float(fix.longitude_deg),
        altitude=float(fix.height_m),
        position_covariance=covariance,
        position_covariance_type=2,  # COVARIANCE_TYPE_DIAGONAL_KNOWN
    )
    return navsat, T[NMEA_SENTENCE](header=head, sentence=gga_sentence(fix))


def quality_from_status(navsat: Any) -> FixQuality:
    """A fix quality for a NavSatFix without its GGA sentence.

    ``GBAS_FIX`` is RTK fixed when the reported horizontal SD is under 5 cm, else RTK float
    (NavSatFix cannot tell them apart; the covariance of a fixed solution is centimetres).
    """
    status = int(navsat.status.status)
    if status < 0:
        return FixQuality.NONE
    if status == 0:
        return FixQuality.SINGLE
    if status == 1:
        return FixQuality.DGPS
    sigma_h = math.sqrt(max(navsat.position_covariance[0], navsat.position_covariance[4], 0.0))
    return FixQuality.RTK_FIXED if sigma_h < 0.05 else FixQuality.RTK_FLOAT


def gnss_fix(navsat: Any, gga: tuple[FixQuality, int] | None) -> GnssFix:
    """The fix of a NavSatFix; quality and satellites from its GGA when there is one."""
    quality, satellites = gga if gga is not None else (quality_from_status(navsat), 0)
    covariance = np.asarray(navsat.position_covariance, float)
    return GnssFix(
        seconds(navsat.header.stamp),
        float(navsat.latitude),
        float(navsat.longitude),
        float(navsat.altitude),
        quality,
        satellites,
        np.sqrt(np.maximum(covariance[[0, 4, 8]], 0.0)),
    )


# -- LiDAR -----------------------------------------------------------------------------------

_DATATYPES = {1: "i1", 2: "u1", 3: "<i2", 4: "<u2", 5: "<i4", 6: "<u4", 7: "<f4", 8: "<f8"}


def _cloud_layout(float_type: str, intensity: bool) -> list[tuple[str, int, int]]:
    """(name, offset, ROS datatype) of the point fields, each aligned to its size."""
    wide = float_type == "float64"
    coord, coord_size = (8, 8) if wide else (7, 4)
    fields = [("x", 0, coord), ("y", coord_size, coord), ("z", 2 * coord_size, coord)]
    offset = 3 * coord_size
    if intensity:
        fields.append(("intensity", offset, 7))
        offset += 4
    fields.append(("ring", offset, 4))
    offset += 2
    offset += -offset % coord_size  # align the time field
    fields.append(("time", offset, coord))
    return fields


def _dtype(fields: list[tuple[str, int, int]], point_step: int) -> np.dtype:
    return np.dtype(
        {
            "names": [name for name, _, _ in fields],
            "formats": [_DATATYPES[kind] for _, _, kind in fields],
            "offsets": [offset for _, offset, _ in fields],
            "itemsize": point_step,
        }
    )


def point_cloud(scan: LidarScan, frame_id: str, float_type: str = "float32") -> Any:
    """``sensor_msgs/PointCloud2`` of a sweep (stamp: its start; ``time`` after it)."""
    fields = _cloud_layout(float_type, scan.intensity is not None)
    coord_size = 8 if float_type == "float64" else 4
    last = fields[-1]
    point_step = last[1] + coord_size
    dtype = _dtype(fields, point_step)
    n = len(scan.points_m)
    packed = np.zeros(n, dtype=dtype)
    points = np.asarray(scan.points_m)
    packed["x"], packed["y"], packed["z"] = points[:, 0], points[:, 1], points[:, 2]
    if scan.intensity is not None:
        packed["intensity"] = scan.intensity
    packed["ring"] = scan.ring
    packed["time"] = scan.time_offset_s
    point_field = T["sensor_msgs/msg/PointField"]
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(scan.stamp_s, frame_id),
        height=1,
        width=n,
        fields=[point_field(name=k, offset=o, datatype=d, count=1) for k, o, d in fields],
        is_bigendian=False,
        point_step=point_step,
        row_step=point_step * n,
        data=packed.view(np.uint8).reshape(-1),
        is_dense=True,
    )


def lidar_scan(cloud: Any, sweep_duration_s: float, extrinsics: Extrinsics) -> LidarScan:
    """The sweep of a PointCloud2 (non-finite points dropped).

    Reads ``x``, ``y``, ``z``, ``ring``, and the firing time as ``time`` (seconds after the
    stamp) or ``t`` (nanoseconds, Ouster), and ``intensity`` when present (clipped to 0-255).

    Raises:
        RosConversionError: If a field it needs is missing or not a number.
    """
    if cloud.is_bigendian:
        raise RosConversionError("big-endian PointCloud2 is not supported")
    fields = {f.name: f for f in cloud.fields}
    time_name = "time" if "time" in fields else "t" if "t" in fields else None
    for need in ("x", "y", "z", "ring"):
        if need not in fields:
            raise RosConversionError(
                f"PointCloud2 has no {need!r} field (fields: {', '.join(fields) or 'none'})"
            )
    if time_name is None:
        raise RosConversionError(
            f"PointCloud2 has no per-point 'time' or 't' field (fields: {', '.join(fields)})"
        )
    used = ["x", "y", "z", "ring", time_name] + (["intensity"] if "intensity" in fields else [])
    for name in used:
        if fields[name].datatype not in _DATATYPES:
            raise RosConversionError(
                f"PointCloud2 field {name!r} has datatype {fields[name].datatype}"
            )
    dtype = _dtype(
        [(name, fields[name].offset, fields[name].datatype) for name in used], cloud.point_step
    )
    n = int(cloud.width) * int(cloud.height)
    data = np.asarray(cloud.data, dtype=np.uint8)
    if len(data) < n * cloud.point_step:
        raise RosConversionError(
            f"PointCloud2 holds {len(data)} bytes, {n} points of {cloud.point_step} need more"
        )
    packed = np.frombuffer(data[: n * cloud.point_step].tobytes(), dtype=dtype)
    points = np.column_stack([packed["x"], packed["y"], packed["z"]]).astype(float)
    keep = np.isfinite(points).all(axis=1)
    points = points[keep]
    offsets = packed[time_name][keep].astype(float)
    if time_name == "t":
        offsets = offsets * 1e-9
    intensity = None
    if "intensity" in fields:
        intensity = np.clip(np.rint(packed["intensity"][keep]), 0, 255).astype(np.uint8)
    return LidarScan(
        stamp_s=seconds(cloud.header.stamp),
        sweep_duration_s=sweep_duration_s,
        points_m=points,
        range_m=np.linalg.norm(points, axis=1),
        ring=packed["ring"][keep].astype(np.int64),
        azimuth_rad=np.arctan2(points[:, 1], points[:, 0]),
        time_offset_s=offsets,
        extrinsics=extrinsics,
        intensity=intensity,
    )


# -- camera ----------------------------------------------------------------------------------


def camera_messages(frame: CameraFrame, frame_id: str) -> tuple[Any, Any]:
    """``sensor_msgs/Image`` (rgb8) and ``sensor_msgs/CameraInfo`` of one frame."""
    image = np.ascontiguousarray(frame.image_rgb, dtype=np.uint8)
    height, width = image.shape[:2]
    head = header(frame.stamp_s, frame_id)
    k = frame.intrinsics.matrix()
    projection = np.zeros((3, 4))
    projection[:, :3] = k
    msg = T["sensor_msgs/msg/Image"](
        header=head,
        height=height,
        width=width,
        encoding="rgb8",
        is_bigendian=0,
        step=3 * width,
        data=image.reshape(-1),
    )
    info = T["sensor_msgs/msg/CameraInfo"](
        header=head,
        height=frame.intrinsics.height_px,
        width=frame.intrinsics.width_px,
        distortion_model="plumb_bob",
        d=np.asarray(frame.intrinsics.distortion, float),
        k=k.reshape(9),
        r=np.eye(3).reshape(9),
        p=projection.reshape(12),
        binning_x=0,
        binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )
    return msg, info


def camera_frame(image: Any, info: Any, extrinsics: Extrinsics) -> CameraFrame:
    """The frame of an Image (rgb8, bgr8 or mono8) and its CameraInfo.

    Raises:
        RosConversionError: For another encoding or a distortion model other than plumb_bob.
    """
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1}.get(image.encoding)
    if channels is None:
        raise RosConversionError(f"Image encoding {image.encoding!r} (rgb8, bgr8, mono8 only)")
    if info.distortion_model not in ("plumb_bob", "") or len(info.d) not in (0, 5):
        raise RosConversionError(
            f"CameraInfo distortion_model {info.distortion_model!r} with {len(info.d)} "
            "coefficients (plumb_bob, 5, only)"
        )
    rows = np.asarray(image.data, dtype=np.uint8).reshape(image.height, image.step)
    pixels = rows[:, : image.width * channels].reshape(image.height, image.width, channels)
    if image.encoding == "bgr8":
        pixels = pixels[:, :, ::-1]
    elif channels == 1:
        pixels = np.repeat(pixels, 3, axis=2)
    k = np.asarray(info.k, float)
    distortion = tuple(float(v) for v in info.d) if len(info.d) else (0.0,) * 5
    intrinsics = CameraIntrinsics(
        int(info.width),
        int(info.height),
        float(k[0]),
        float(k[4]),
        float(k[2]),
        float(k[5]),
        distortion,  # type: ignore[arg-type]
    )
    return CameraFrame(
        seconds(image.header.stamp), np.ascontiguousarray(pixels), intrinsics, extrinsics
    )


# -- wheel encoders --------------------------------------------------------------------------


def joint_state(odometry: WheelOdometry) -> Any:
    """``sensor_msgs/JointState`` of the wheels' encoder angles."""
    angle = np.asarray(odometry.ticks, float) * (2.0 * np.pi / odometry.ticks_per_revolution)
    return T["sensor_msgs/msg/JointState"](
        header=header(odometry.stamp_s, BASE_FRAME),
        name=list(WHEEL_JOINTS),
        position=angle,
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )


def wheel_odometry(
    state: Any, ticks_per_revolution: int, wheel_radius_m: float, track_m: float
) -> WheelOdometry:
    """Encoder counts of a JointState of the four wheels (by name).

    Raises:
        RosConversionError: If a wheel's joint is missing.
    """
    names = list(state.name)
    missing = [name for name in WHEEL_JOINTS if name not in names]
    if missing:
        raise RosConversionError(
            f"JointState has no joint {missing[0]!r} (joints: {', '.join(names) or 'none'})"
        )
    angle = np.array([state.position[names.index(name)] for name in WHEEL_JOINTS], float)
    ticks = np.rint(angle * ticks_per_revolution / (2.0 * np.pi)).astype(np.int64)
    return WheelOdometry(
        seconds(state.header.stamp), ticks, ticks_per_revolution, wheel_radius_m, track_m
    )
