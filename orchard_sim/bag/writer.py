"""A run as a ROS 2 bag: rosbag2 in MCAP storage, written with ``rosbags`` as the run goes.

:class:`BagRecorder` is a recorder (the interface of
:class:`~orchard_sim.viz.recorder.NullRecorder`) that the closed loop hands every sensor
message the nav stack gets, the poses and the plan. Topics and QoS come from the scenario's
``bag:`` section (:class:`~orchard_sim.config.BagConfig`). What is written:

- ``/tf_static`` (transient local, once at t = 0): ``map -> odom`` (identity: the localizers
  estimate in the map frame), ``base_link -> lidar_link, imu_link, gnss_link,
  camera_optical_frame`` at the mounts the robot *believes* (its calibration), and the true
  mounts under ``ground_truth/base_link -> ground_truth/<frame>``;
- ``/clock`` every control period; ``/tf`` every control period: ``odom -> base_link`` (the
  estimate, once there is one) and ``map -> ground_truth/base_link`` (the truth);
- ``/ground_truth/odom`` and ``/localization/odom`` (``nav_msgs/Odometry``, the estimate's
  covariance with it), ``/plan`` (``nav_msgs/Path``) when the mission is planned;
- the sensor topics of :mod:`orchard_sim.bag.ros`, header stamps the sensor stamps.

A message's log (receive) time is when the nav stack was handed it: the control period it
arrived in, nudged up by nanoseconds so that log times are strictly increasing in the order
the nav stack took the messages; ``/clock`` closes each period. Replay
(:mod:`orchard_sim.bag.replay`) relies on exactly that order.

``metadata.yaml``'s ``custom_data`` holds ``orchard_sim.robot``: what the robot was given of
itself and its site (geodetic origin, site field, limits, wheel and LiDAR spec, surveyed
tags), the belief side only, as JSON; replay builds the nav stack's context from it.

The bag is staged beside its folder and moved into place when the run ends; a run that fails
leaves nothing behind.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as _QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from nav_stack.atomic_io import replace_folder
from nav_stack.messages import (
    CameraFrame,
    Extrinsics,
    GnssFix,
    ImuSample,
    LidarScan,
    NavContext,
    PoseEstimate,
    WheelOdometry,
)
from nav_stack.planning.path import PlannedPath
from orchard_sim.bag import cdr, ros
from orchard_sim.config import BagConfig
from orchard_sim.viz.recorder import NullRecorder

ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
ROBOT_KEY = "orchard_sim.robot"
"""``custom_data`` key of the robot description in ``metadata.yaml``."""

_ZERO = _QosTime(0, 0)


def _qos(depth: int, reliable: bool, latched: bool = False) -> Qos:
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        _ZERO,
        _ZERO,
        QosLiveliness.AUTOMATIC,
        _ZERO,
        False,
    )


_RELIABLE = _qos(10, True)
_LATCHED = _qos(1, True, latched=True)
_CLOCK = _qos(1, True)


def context_dict(context: NavContext) -> dict[str, Any]:
    """The JSON-able part of a :class:`NavContext` that is not a mount (those go in /tf)."""
    out: dict[str, Any] = {
        "geodetic_origin": [float(v) for v in context.geodetic_origin],
        "magnetic_field_enu_t": [float(v) for v in context.magnetic_field_enu_t],
        "cruise_speed_mps": context.cruise_speed_mps,
        "turn_speed_mps": context.turn_speed_mps,
        "max_speed_mps": context.max_speed_mps,
        "max_angular_rate_radps": context.max_angular_rate_radps,
        "max_accel_mps2": context.max_accel_mps2,
        "footprint_length_m": context.footprint_length_m,
        "footprint_width_m": context.footprint_width_m,
    }
    tags = context.tag_map
    if tags is not None:
        out["tag_map"] = {
            "family": tags.family,
            "size_m": float(tags.size_m),
            "tag_id": [int(v) for v in tags.tag_id],
            "centre_xyz_m": np.asarray(tags.centre_xyz_m, float).tolist(),
            "normal_xy": np.asarray(tags.normal_xy, float).tolist(),
        }
    return out


def staged_bag(target: Path) -> Path:
    """A path for rosbags to create the bag at, in a private folder beside ``target``."""
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    return staging / target.name


class BagRecorder(NullRecorder):
    """Writes the run as a rosbag2 folder ``path`` (``metadata.yaml`` + ``<name>.mcap``).

    Use it as a context manager around the run: on success the bag is moved into place
    (an earlier bag there is replaced only then), on an error it is removed.

    Args:
        path: The bag folder to write (its parent is created).
        config: Topics, QoS, point type, camera and compression.
    """

    def __init__(self, path: str | Path, config: BagConfig) -> None:
        self.target = Path(path)
        self.config = config
        self.topics = config.topics
        reliable = config.sensor_qos == "reliable"
        self._sensor_qos = _qos(10 if reliable else 5, reliable)
        self._staged = staged_bag(self.target)
        try:
            self._writer = Writer(self._staged, version=9, storage_plugin=StoragePlugin.MCAP)
            if config.compression == "zstd":
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.open()
        except BaseException:
            self.abort()
            raise
        self._connections: dict[str, Any] = {}
        self._last_ns = -1
        self._robot: dict[str, Any] = {}
        self._closed = False
        self.messages: dict[str, int] = {}
        """Messages written per topic."""
        self.bytes_written = 0

    # -- plumbing ----------------------------------------------------------------------------

    def _connection(self, topic: str, msgtype: str, qos: Qos) -> Any:
        """The topic's connection, added on its first message.

        (Adding one writes records into the open chunk: the writer must have one thread. A
        writer thread was tried and measured: it made the run slower, the MCAP writer and
        zstd holding the GIL against the simulation.)
        """
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._writer.add_connection(
                topic, msgtype, typestore=ros.TYPESTORE, offered_qos_profiles=[qos]
            )
            self._connections[topic] = connection
        return connection

    def _write(self, topic: str, message: Any, time_s: float, qos: Qos | None = None) -> None:
        """Serialise and write at log time ``time_s`` (strictly after the last message)."""
        msgtype = message.__msgtype__
        self._write_raw(topic, msgtype, ros.TYPESTORE.serialize_cdr(message, msgtype), time_s, qos)

    def _write_raw(
        self, topic: str, msgtype: str, data: Any, time_s: float, qos: Qos | None = None
    ) -> None:
        """Write CDR bytes at log time ``time_s`` (strictly after the last message)."""
        log_ns = max(round(time_s * 1e9), self._last_ns + 1)
        self._last_ns = log_ns
        self._writer.write(self._connection(topic, msgtype, qos or _RELIABLE), log_ns, data)
        self.messages[topic] = self.messages.get(topic, 0) + 1
        self.bytes_written += len(data)

    # -- the recorder interface --------------------------------------------------------------

    def robot(self, context: NavContext, mounts: dict[str, tuple[Extrinsics, Extrinsics]]) -> None:
        """``/tf_static``: believed mounts under base_link, true ones under ground_truth/."""
        self._robot = context_dict(context)
        identity = Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
        transforms = [ros.transform(0.0, ros.MAP_FRAME, ros.ODOM_FRAME, identity)]
        for name, (believed, _) in mounts.items():
            transforms.append(ros.transform(0.0, ros.BASE_FRAME, ros.SENSOR_FRAMES[name], believed))
        for name, (_, truth) in mounts.items():
            transforms.append(
                ros.transform(
                    0.0,
                    ros.TRUTH_PREFIX + ros.BASE_FRAME,
                    ros.TRUTH_PREFIX + ros.SENSOR_FRAMES[name],
                    truth,
                )
            )
        message = ros.T["tf2_msgs/msg/TFMessage"](transforms=transforms)
        self._write(self.topics.tf_static, message, 0.0, _LATCHED)

    def planned(self, time_s: float, path: PlannedPath) -> None:
        """``/plan``: the planned path as ``nav_msgs/Path`` (latched)."""
        poses = []
        for (x, y), heading in zip(path.points_xy_m, path.heading_rad, strict=True):
            q = np.array([np.cos(heading / 2), 0.0, 0.0, np.sin(heading / 2)])
            poses.append(
                ros.T["geometry_msgs/msg/PoseStamped"](
                    header=ros.header(time_s, ros.MAP_FRAME),
                    pose=ros.T["geometry_msgs/msg/Pose"](
                        position=ros.T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                        orientation=ros.quaternion(q),
                    ),
                )
            )
        message = ros.T["nav_msgs/msg/Path"](header=ros.header(time_s, ros.MAP_FRAME), poses=poses)
        self._write(self.topics.plan, message, time_s, _LATCHED)

    def reading(self, time_s: float, name: str, reading: Any, truth: Any) -> None:
        """A sensor message, as the nav stack was handed it at ``time_s``."""
        topics, qos = self.topics, self._sensor_qos
        frames = ros.SENSOR_FRAMES
        if isinstance(reading, ImuSample):
            imu, magnetic = cdr.imu(reading, frames["imu"])
            self._write_raw(topics.imu, "sensor_msgs/msg/Imu", imu, time_s, qos)
            self._write_raw(
                topics.magnetic_field, "sensor_msgs/msg/MagneticField", magnetic, time_s, qos
            )
        elif isinstance(reading, GnssFix):
            navsat, gga = ros.gnss_messages(reading, frames["gnss_antenna"])
            self._write(topics.gnss, navsat, time_s, qos)
            self._write(topics.gnss_nmea, gga, time_s, qos)
        elif isinstance(reading, LidarScan):
            self._robot.setdefault("lidar", {"sweep_duration_s": reading.sweep_duration_s})
            cloud = ros.point_cloud(reading, frames["lidar"], self.config.point_type)
            self._write(topics.lidar, cloud, time_s, qos)
        elif isinstance(reading, WheelOdometry):
            self._robot.setdefault(
                "wheels",
                {
                    "ticks_per_revolution": reading.ticks_per_revolution,
                    "radius_m": reading.wheel_radius_m,
                    "track_m": reading.track_m,
                },
            )
            self._write(topics.wheels, ros.joint_state(reading), time_s, qos)
        elif isinstance(reading, CameraFrame) and self.config.camera == "raw":
            image, info = ros.camera_messages(reading, frames["camera"])
            self._write(topics.camera_image, image, time_s, qos)
            self._write(topics.camera_info, info, time_s, qos)

    def poses(self, time_s: float, truth_state: Any, estimate: PoseEstimate | None) -> None:
        """Close the control period: ``/clock``, the truth and the estimate, ``/tf``."""
        self._write_raw(
            self.topics.clock, "rosgraph_msgs/msg/Clock", cdr.clock(time_s), time_s, _CLOCK
        )
        truth_frame = ros.TRUTH_PREFIX + ros.BASE_FRAME
        truth = cdr.odometry(
            time_s,
            truth_frame,
            truth_state.position_m,
            truth_state.quat_wxyz,
            truth_state.linear_velocity_mps,
            truth_state.angular_velocity_radps,
        )
        self._write_raw(self.topics.odometry_truth, ODOMETRY, truth, time_s)
        transforms = [
            (
                time_s,
                ros.MAP_FRAME,
                truth_frame,
                Extrinsics(truth_state.position_m, truth_state.quat_wxyz),
            )
        ]
        if estimate is not None:
            odometry = cdr.odometry(
                estimate.stamp_s,
                ros.BASE_FRAME,
                estimate.position_m,
                estimate.quat_wxyz,
                estimate.linear_velocity_mps,
                covariance=estimate.covariance,
            )
            self._write_raw(self.topics.odometry_estimate, ODOMETRY, odometry, time_s)
            transforms.append(
                (
                    estimate.stamp_s,
                    ros.ODOM_FRAME,
                    ros.BASE_FRAME,
                    Extrinsics(estimate.position_m, estimate.quat_wxyz),
                )
            )
        self._write_raw(self.topics.tf, TF_MESSAGE, cdr.tf_message(transforms), time_s)

    def close(self) -> None:
        """Write ``metadata.yaml`` (with the robot description) and close the MCAP file."""
        if self._closed:
            return
        self._closed = True
        self._writer.set_custom_data(ROBOT_KEY, json.dumps(self._robot))
        self._writer.close()

    # -- landing -----------------------------------------------------------------------------

    def abort(self) -> None:
        """Remove the staged bag (the run failed)."""
        shutil.rmtree(self._staged.parent, ignore_errors=True)

    def land(self) -> None:
        """Close, and move the bag into place (replacing an earlier one only now)."""
        self.close()
        replace_folder(self._staged, self.target)
        shutil.rmtree(self._staged.parent, ignore_errors=True)

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, kind: Any, error: Any, traceback: Any) -> None:
        if kind is None:
            self.land()
        else:
            try:
                if not self._closed:
                    self._closed = True
                    self._writer.close()
            finally:
                self.abort()
