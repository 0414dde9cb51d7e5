"""The nav stack on a recorded ROS 2 bag: ``orchard-sim replay BAG --nav LOCALIZER``.

A bag is a rosbag2 folder (MCAP or sqlite3 storage, read with ``rosbags``) or a bare
``.mcap`` file (read with ``mcap``). Its topics are mapped to the nav stack's messages by the
names of :class:`~orchard_sim.config.BagTopicsConfig` (:mod:`orchard_sim.bag.ros` converts
them); each sensor's mount is read from ``/tf_static`` (``base_link`` to the frame its
messages name). What the robot knows of itself and its site that no ROS message carries
(geodetic origin, site field, limits, wheel and LiDAR spec, surveyed tags) comes from the
bag's ``orchard_sim.robot`` metadata (a bag from ``orchard-sim run --bag``) or from a robot
file (:class:`RobotFile`, YAML or JSON, the same fields).

Messages are handed to the localizer in log-time order, as a robot's nav stack receives them;
its estimate is taken at every ``/clock`` message (the control periods of a run's bag) or,
in a bag without a clock, every ``1 / rate_hz`` of log time. A run's bag thus replays the
closed loop's calls in the same order: the estimates are the run's, to the nanosecond
rounding of ROS stamps where the messages are the same (float64 points: ``bag.point_type``).

With ground truth in the bag (``/ground_truth/odom``) the run's localisation metrics are
computed against it (in the frame of ``/plan`` when the bag has it); with RTK-fixed fixes,
``loc_rtk_horizontal_rmse`` (the estimate's antenna position against each fixed fix).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from nav_stack import registry
from nav_stack.atomic_io import atomic_folder
from nav_stack.geometry import (
    geodetic_to_enu,
    matrix_to_quat,
    polyline_arc_length,
    quat_to_matrix,
    unit_quat,
)
from nav_stack.messages import Extrinsics, FixQuality, NavContext, TagMap
from nav_stack.planning.path import PlannedPath
from orchard_sim.bag import ros
from orchard_sim.bag.writer import ROBOT_KEY
from orchard_sim.config import (
    BagTopicsConfig,
    ScenarioError,
    format_validation_error,
    read_yaml_file,
)
from orchard_sim.scoring.integrity import integrity_metrics
from orchard_sim.scoring.metrics import Metric, write_metrics
from orchard_sim.scoring.navigation import (
    EstimateTrack,
    localization_metrics,
    mode_fractions,
    timing_metrics,
)
from orchard_sim.sim.truth import GroundTruth, write_tum

EXPECTED_TYPES = {
    "clock": "rosgraph_msgs/msg/Clock",
    "lidar": "sensor_msgs/msg/PointCloud2",
    "imu": "sensor_msgs/msg/Imu",
    "magnetic_field": "sensor_msgs/msg/MagneticField",
    "gnss": "sensor_msgs/msg/NavSatFix",
    "gnss_nmea": ros.NMEA_SENTENCE,
    "camera_image": "sensor_msgs/msg/Image",
    "camera_info": "sensor_msgs/msg/CameraInfo",
    "wheels": "sensor_msgs/msg/JointState",
    "odometry_truth": "nav_msgs/msg/Odometry",
    "odometry_estimate": "nav_msgs/msg/Odometry",
    "plan": "nav_msgs/msg/Path",
    "tf": "tf2_msgs/msg/TFMessage",
    "tf_static": "tf2_msgs/msg/TFMessage",
}
"""The message type each mapped topic must have."""

NEEDS = {
    "gnss_ins_ekf": ("imu", "magnetic_field", "gnss"),
    "rtk_only": ("imu", "magnetic_field", "gnss"),
    "ins_only": ("imu", "magnetic_field"),
    "ndt": ("imu", "magnetic_field", "lidar", "gnss"),
    "ndt_only": ("imu", "magnetic_field", "lidar", "gnss"),
    "kiss_icp_ins": ("imu", "magnetic_field", "lidar"),
    "sift_icp_ins": ("imu", "magnetic_field", "lidar"),
    "lio_sam": ("imu", "magnetic_field", "lidar"),
    "lio_sam_gnss": ("imu", "magnetic_field", "lidar", "gnss"),
    "april_lio_sam": ("imu", "magnetic_field", "lidar", "camera_image", "camera_info"),
    "april_lio_sam_gnss": (
        "imu",
        "magnetic_field",
        "lidar",
        "gnss",
        "camera_image",
        "camera_info",
    ),
}
"""Topics each built-in localizer cannot start without (a plug-in: at least one sensor)."""

SENSOR_TOPICS = ("lidar", "imu", "gnss", "camera_image", "wheels")


class BagError(ValueError):
    """A bag (or robot file) that cannot be replayed; the message is one line."""


# -- the robot file --------------------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class WheelSpec(_Strict):
    """The wheel encoders' spec: counts per revolution, rolling radius, track."""

    ticks_per_revolution: Annotated[int, Field(ge=1)]
    radius_m: Annotated[float, Field(gt=0.0)]
    track_m: Annotated[float, Field(gt=0.0)]


class LidarSpec(_Strict):
    """The LiDAR's sweep duration (1 / its rotation rate)."""

    sweep_duration_s: Annotated[float, Field(gt=0.0)]


class TagMapSpec(_Strict):
    """Surveyed AprilTags (see :class:`~nav_stack.messages.TagMap`)."""

    family: str
    size_m: Annotated[float, Field(gt=0.0)]
    tag_id: list[int]
    centre_xyz_m: list[tuple[float, float, float]]
    normal_xy: list[tuple[float, float]]


class RobotFile(_Strict):
    """What the robot knows of itself and its site that no ROS message carries."""

    geodetic_origin: tuple[float, float, float] = Field(
        description="latitude_deg, longitude_deg, height_m of the map frame's origin"
    )
    magnetic_field_enu_t: tuple[float, float, float] = Field(
        description="the site's field in the map frame (a field model's, e.g. the WMM)"
    )
    cruise_speed_mps: Annotated[float, Field(gt=0.0)] = 1.0
    turn_speed_mps: Annotated[float, Field(gt=0.0)] = 0.5
    max_speed_mps: Annotated[float, Field(gt=0.0)] = 1.5
    max_angular_rate_radps: Annotated[float, Field(gt=0.0)] = 1.5
    max_accel_mps2: Annotated[float, Field(gt=0.0)] = 1.0
    footprint_length_m: Annotated[float, Field(gt=0.0)] = 0.93
    footprint_width_m: Annotated[float, Field(gt=0.0)] = 0.70
    wheels: WheelSpec | None = None
    lidar: LidarSpec | None = None
    tag_map: TagMapSpec | None = None


def _robot_file(data: Any, source: str) -> RobotFile:
    if not isinstance(data, dict):
        kind = type(data).__name__
        raise BagError(f"{source}: a robot description must be a mapping, not a {kind}")
    try:
        return RobotFile.model_validate(data)
    except ValidationError as error:
        raise BagError(format_validation_error(source, error)) from None


def load_robot_file(path: Path) -> RobotFile:
    """Read a robot file (YAML or JSON), as strictly as a scenario (no aliases, no repeats).

    Raises:
        BagError: Naming the file, the field and the value.
    """
    try:
        data = read_yaml_file(path, "robot description")
    except ScenarioError as error:
        raise BagError(str(error)) from None
    return _robot_file(data, str(path))


# -- reading a bag ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Topic:
    """A topic of a bag: its message type and count."""

    name: str
    msgtype: str
    count: int


class BagSource:
    """Messages of a bag in log-time order, deserialised.

    A rosbag2 folder, or a bare ``.mcap`` or ``.db3`` storage file.

    Raises:
        BagError: If the path is no bag, or the bag is truncated or corrupt.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.topics: dict[str, Topic] = {}
        self.custom_data: dict[str, str] = {}
        if not path.exists():
            raise BagError(f"{path}: no such bag (a rosbag2 folder or an .mcap file)")
        if path.is_dir() and not (path / "metadata.yaml").is_file():
            raise BagError(f"{path}: a folder without metadata.yaml is not a rosbag2")
        if not path.is_dir() and path.suffix not in (".mcap", ".db3"):
            raise BagError(f"{path}: not a rosbag2 folder, an .mcap or a .db3 file")
        from rosbags.highlevel import AnyReader

        try:
            self._any = AnyReader([path], default_typestore=ros.TYPESTORE)
            self._any.open()
            for name, info in self._any.topics.items():
                self.topics[name] = Topic(name, info.msgtype or "", info.msgcount)
            custom = getattr(self._any.readers[0], "storage", None)
            custom = None if custom is None else custom.metadata.custom
            if not custom and path.suffix == ".mcap":
                custom = _mcap_custom_data(path)
        except Exception as error:  # rosbags raises many kinds for a broken file
            raise BagError(
                f"{path}: cannot be read as a rosbag2: {_one_line(error)}{_size_note(path)}"
            ) from None
        self.custom_data = {str(k): str(v) for k, v in (custom or {}).items()}

    def messages(self, topics: set[str]) -> Iterator[tuple[str, int, Any]]:
        """(topic, log time ns, message) of the named topics, in log-time order.

        Raises:
            BagError: Naming the topic and log time where the bag breaks off or is corrupt.
        """
        connections = [c for c in self._any.connections if c.topic in topics]
        if not connections:
            return
        last: tuple[str | None, int] = (None, 0)
        try:
            for connection, log_ns, raw in self._any.messages(connections=connections):
                last = (connection.topic, log_ns)
                yield connection.topic, log_ns, self._any.deserialize(raw, connection.msgtype)
        except Exception as error:
            topic, log_ns = last
            where = f"after {topic} at log time {log_ns} ns" if topic else "at its first message"
            raise BagError(
                f"{self.path}: breaks off {where}: {_one_line(error)} (truncated or corrupt?)"
            ) from None

    def close(self) -> None:
        """Release the files."""
        self._any.close()


def _mcap_custom_data(path: Path) -> dict[str, str] | None:
    """``custom_data`` of the rosbag2 metadata record a rosbag2 MCAP file carries."""
    from mcap.reader import make_reader

    with path.open("rb") as stream:
        for record in make_reader(stream).iter_metadata():
            if record.name == "rosbag2" and "serialized_metadata" in record.metadata:
                info = yaml.safe_load(record.metadata["serialized_metadata"]) or {}
                info = info.get("rosbag2_bagfile_information", info) or {}  # ROS: bare
                custom = info.get("custom_data")
                return dict(custom) if custom else None
    return None


def _size_note(path: Path) -> str:
    """Where the storage file ends (a truncated bag's last offset)."""
    files = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3")) if path.is_dir() else [path]
    if not files:
        return ""
    return f" ({files[0].name} ends at byte {files[0].stat().st_size}: truncated?)"


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text[:200]


# -- replay ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReplayResult:
    """What a replay produced."""

    estimate: EstimateTrack
    metrics: dict[str, Metric]
    truth: GroundTruth | None
    modes: np.ndarray


class _StaticTree:
    """``/tf_static`` as child -> (parent, pose); poses composed up to ``base_link``."""

    def __init__(self) -> None:
        self.parent: dict[str, tuple[str, Extrinsics]] = {}

    def add(self, message: Any) -> None:
        for tf in message.transforms:
            self.parent[tf.child_frame_id] = (tf.header.frame_id, ros.extrinsics_of(tf))

    def mount(self, frame: str) -> Extrinsics | None:
        """The pose of ``frame`` in ``base_link`` (None when no chain leads there)."""
        rotation, translation = np.eye(3), np.zeros(3)
        seen = 0
        direct: Extrinsics | None = None
        while frame != ros.BASE_FRAME:
            link = self.parent.get(frame)
            if link is None or seen > 32:
                return None
            frame, pose = link
            direct = pose
            r = quat_to_matrix(unit_quat(pose.quat_wxyz))
            rotation, translation = r @ rotation, r @ translation + np.asarray(pose.translation_m)
            seen += 1
        if seen == 1:  # a direct child: its pose as stored, bit for bit
            return direct
        return Extrinsics(translation, matrix_to_quat(rotation))


class _Pairs:
    """Messages that come in two parts (Imu + MagneticField, ...), matched by stamp.

    A first part waits for its partner of the same stamp; it is given up (made with the
    latest partner seen, or none) when the next first part arrives, at a control tick, or at
    the end.
    """

    def __init__(self) -> None:
        self.pending: Any = None
        self.latest_partner: Any = None

    def first(self, message: Any) -> Any:
        """Take a first part; return the one it displaces (to be made alone), if any."""
        displaced, self.pending = self.pending, message
        return displaced

    def partner(self, message: Any) -> Any:
        """Take a second part; return the first part it completes, if any."""
        self.latest_partner = message
        if self.pending is not None and ros.time_ns(self.pending.header.stamp) == ros.time_ns(
            message.header.stamp
        ):
            done, self.pending = self.pending, None
            return done
        return None

    def flush(self) -> Any:
        """The waiting first part, given up on."""
        done, self.pending = self.pending, None
        return done


def _tag_map(spec: TagMapSpec | None) -> TagMap | None:
    if spec is None:
        return None
    return TagMap(
        spec.family,
        spec.size_m,
        np.array(spec.tag_id, dtype=np.int64),
        np.array(spec.centre_xyz_m, float).reshape(-1, 3),
        np.array(spec.normal_xy, float).reshape(-1, 2),
    )


def _plan(message: Any) -> PlannedPath | None:
    poses = message.poses
    if len(poses) < 2:
        return None
    xy = np.array([[p.pose.position.x, p.pose.position.y] for p in poses])
    q = np.array([ros.quat_wxyz(p.pose.orientation) for p in poses])
    heading = np.unwrap(2.0 * np.arctan2(q[:, 3], q[:, 0]))
    n = len(xy)
    return PlannedPath(
        xy, heading, np.zeros(n), polyline_arc_length(xy), np.zeros(n), np.zeros(n, bool)
    )


def _truth(rows: list[tuple[float, Any]]) -> GroundTruth:
    n = len(rows)
    time_s = np.array([t for t, _ in rows])
    position = np.array([ros.xyz(m.pose.pose.position) for _, m in rows]).reshape(n, 3)
    quat = np.array([ros.quat_wxyz(m.pose.pose.orientation) for _, m in rows]).reshape(n, 4)
    body_v = np.array([ros.xyz(m.twist.twist.linear) for _, m in rows]).reshape(n, 3)
    world_v = np.einsum(
        "nij,nj->ni", np.array([quat_to_matrix(unit_quat(q)) for q in quat]), body_v
    )
    omega = np.array([ros.xyz(m.twist.twist.angular) for _, m in rows]).reshape(n, 3)
    return GroundTruth(time_s, position, quat, world_v, omega, np.zeros((n, 3)), np.zeros((n, 4)))


def _rtk_metric(fixes: list[Any], track: EstimateTrack, context: NavContext) -> dict[str, Metric]:
    """The estimate's antenna position against RTK-fixed fixes (nearest estimate in 10 ms)."""
    fixed = [f for f in fixes if f.quality == FixQuality.RTK_FIXED]
    if not fixed or len(track) == 0:
        return {}
    stamps = np.array([f.stamp_s for f in fixed])
    enu = geodetic_to_enu(
        np.array([f.latitude_deg for f in fixed]),
        np.array([f.longitude_deg for f in fixed]),
        np.array([f.height_m for f in fixed]),
        context.geodetic_origin,
    )
    index = np.clip(np.searchsorted(track.time_s, stamps), 1, len(track) - 1)
    before = np.abs(track.time_s[index - 1] - stamps) < np.abs(track.time_s[index] - stamps)
    index = np.where(before, index - 1, index)
    close = np.abs(track.time_s[index] - stamps) <= 0.01
    if not close.any():
        return {}
    lever = np.asarray(context.gnss_antenna.translation_m)
    errors = []
    for k in np.flatnonzero(close):
        rotation = quat_to_matrix(unit_quat(track.quat_wxyz[index[k]]))
        antenna = track.position_m[index[k]] + rotation @ lever
        errors.append(np.hypot(*(antenna[:2] - enu[k, :2])))
    return {
        "loc_rtk_horizontal_rmse": Metric(
            float(np.sqrt(np.mean(np.square(errors)))),
            "m",
            "horizontal distance of the estimate's antenna position (believed lever arm) from "
            "each RTK-fixed fix, RMS, estimates associated by nearest stamp within 10 ms",
        ),
        "loc_rtk_fixes": Metric(float(len(errors)), "count", "RTK-fixed fixes compared"),
    }


def replay(
    bag: Path,
    localizer: str,
    params: dict[str, Any] | None = None,
    topics: BagTopicsConfig | None = None,
    robot_file: Path | None = None,
    rate_hz: float = 50.0,
) -> ReplayResult:
    """Run a registered localizer on a bag's messages (see the module docstring).

    Args:
        bag: A rosbag2 folder or an ``.mcap`` file.
        localizer: A registered localizer (not one that needs ground truth).
        params: Its parameters (e.g. ``map_path`` for ``ndt``).
        topics: Topic names (the defaults of a run's bag when None).
        robot_file: A robot description to use instead of the bag's ``orchard_sim.robot``.
        rate_hz: How often to take the estimate when the bag has no ``/clock``.

    Raises:
        BagError: A missing bag, topic, type, mount or description, or a broken bag.
        registry.RegistryError: An unknown localizer or parameter.
    """
    topics = topics or BagTopicsConfig()
    names = topics.model_dump()
    factory = registry.factory("localizer", localizer)
    if getattr(factory, "uses_ground_truth", False):
        raise BagError(
            f"localizer {localizer!r} is fed ground truth, which a recorded robot does not have"
        )
    if getattr(factory, "needs_map", False) and "map_path" not in (params or {}):
        raise BagError(f"localizer {localizer!r} needs a prior map: give --map PATH (a PCD)")
    source = BagSource(bag)
    try:
        return _replay(source, localizer, params or {}, names, robot_file, rate_hz)
    finally:
        source.close()


def _replay(
    source: BagSource,
    localizer_name: str,
    params: dict[str, Any],
    names: dict[str, str],
    robot_file: Path | None,
    rate_hz: float,
) -> ReplayResult:
    bag = source.path
    for kind, topic in names.items():
        info = source.topics.get(topic)
        if info is not None and info.msgtype != EXPECTED_TYPES[kind]:
            raise BagError(
                f"{bag}: topic {topic}: message type {info.msgtype!r}, expected "
                f"{EXPECTED_TYPES[kind]!r}"
            )
    present = {kind for kind, topic in names.items() if topic in source.topics}
    needed = NEEDS.get(localizer_name)
    if needed is None:
        if not present & set(SENSOR_TOPICS):
            raise BagError(f"{bag}: none of the sensor topics is in the bag")
    else:
        for kind in needed:
            if kind not in present:
                raise BagError(
                    f"{bag}: topic {names[kind]} ({EXPECTED_TYPES[kind]}) is missing: "
                    f"{localizer_name} needs it (bag topics: {', '.join(sorted(source.topics))})"
                )
    if robot_file is not None:
        robot = load_robot_file(robot_file)
    elif ROBOT_KEY in source.custom_data:
        try:
            data = json.loads(source.custom_data[ROBOT_KEY])
        except json.JSONDecodeError as error:
            raise BagError(f"{bag}: metadata {ROBOT_KEY} is not JSON: {error.msg}") from None
        robot = _robot_file(data, f"{bag}: metadata {ROBOT_KEY}")
    else:
        raise BagError(
            f"{bag}: has no {ROBOT_KEY} metadata (not a bag of orchard-sim): give --robot FILE"
        )

    # Mounts: /tf_static, and the frame each sensor's first message names.
    static = _StaticTree()
    for _, _, message in source.messages({names["tf_static"]}):
        static.add(message)
    frames: dict[str, str] = {}
    for kind in ("lidar", "imu", "gnss", "camera_image"):
        if kind in present:
            for _, _, message in source.messages({names[kind]}):
                frames[kind] = message.header.frame_id
                break
    mounts: dict[str, Extrinsics] = {}
    for kind, frame in frames.items():
        mount = static.mount(frame)
        if mount is None:
            raise BagError(
                f"{bag}: topic {names[kind]}: frame {frame!r} has no transform to "
                f"{ros.BASE_FRAME} in {names['tf_static']}"
            )
        mounts[kind] = mount
    if "lidar" in present and robot.lidar is None:
        raise BagError(f"{bag}: robot description: lidar.sweep_duration_s is missing")
    if "wheels" in present and robot.wheels is None:
        raise BagError(f"{bag}: robot description: wheels (ticks_per_revolution, ...) missing")
    identity = Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    context = NavContext(
        geodetic_origin=robot.geodetic_origin,
        magnetic_field_enu_t=np.array(robot.magnetic_field_enu_t),
        gnss_antenna=mounts.get("gnss", identity),
        imu=mounts.get("imu", identity),
        cruise_speed_mps=robot.cruise_speed_mps,
        turn_speed_mps=robot.turn_speed_mps,
        max_speed_mps=robot.max_speed_mps,
        max_angular_rate_radps=robot.max_angular_rate_radps,
        max_accel_mps2=robot.max_accel_mps2,
        tag_map=_tag_map(robot.tag_map),
        footprint_length_m=robot.footprint_length_m,
        footprint_width_m=robot.footprint_width_m,
    )
    localizer = registry.create("localizer", localizer_name, context, params)

    by_topic = {topic: kind for kind, topic in names.items()}
    wanted = {
        names[k]
        for k in (*SENSOR_TOPICS, "magnetic_field", "gnss_nmea", "camera_info", "clock")
        if k in present
    }
    for kind in ("odometry_truth", "plan"):
        if kind in present:
            wanted.add(names[kind])
    clocked = "clock" in present
    period_ns = round(1e9 / rate_hz)
    next_tick_ns: int | None = None
    imu_pairs, gnss_pairs, camera_pairs = _Pairs(), _Pairs(), _Pairs()
    update_s: list[float] = []
    rows: list[tuple[float, np.ndarray, np.ndarray, str, np.ndarray]] = []
    modes: list[str] = []
    truth_rows: list[tuple[float, Any]] = []
    fixes: list[Any] = []
    plan: PlannedPath | None = None
    wheels, lidar_spec = robot.wheels, robot.lidar

    def hand(message: Any) -> None:
        tic = time.perf_counter()
        localizer.update(message)
        update_s.append(time.perf_counter() - tic)

    def make_imu(imu: Any) -> None:
        mag = imu_pairs.latest_partner
        hand(ros.imu_sample(imu, mag))

    def make_fix(navsat: Any, gga: Any | None) -> None:
        parsed = None
        if gga is not None and ros.time_ns(gga.header.stamp) == ros.time_ns(navsat.header.stamp):
            try:
                parsed = ros.parse_gga(gga.sentence)
            except ros.RosConversionError as error:
                raise BagError(f"{bag}: topic {names['gnss_nmea']}: {error}") from None
        fix = ros.gnss_fix(navsat, parsed)
        fixes.append(fix)
        hand(fix)

    def make_image(image: Any) -> None:
        info = camera_pairs.latest_partner
        if info is None:
            return  # no calibration yet: a real driver's first frames before camera_info
        try:
            hand(ros.camera_frame(image, info, mounts["camera_image"]))
        except ros.RosConversionError as error:
            raise BagError(f"{bag}: topic {names['camera_image']}: {error}") from None

    def flush() -> None:
        if (imu := imu_pairs.flush()) is not None:
            make_imu(imu)
        if (navsat := gnss_pairs.flush()) is not None:
            make_fix(navsat, None)
        if (image := camera_pairs.flush()) is not None:
            make_image(image)

    def tick(stamp_s: float) -> None:
        flush()
        estimate = localizer.estimate()
        modes.append(localizer.mode)
        if estimate is not None:
            rows.append(
                (
                    estimate.stamp_s,
                    estimate.position_m,
                    estimate.quat_wxyz,
                    estimate.mode,
                    estimate.covariance,
                )
            )

    wall = time.perf_counter()
    first_ns = last_ns = None
    for topic, log_ns, message in source.messages(wanted):
        first_ns = log_ns if first_ns is None else first_ns
        last_ns = log_ns
        kind = by_topic[topic]
        if not clocked:
            if next_tick_ns is None:
                next_tick_ns = log_ns
            while log_ns > next_tick_ns:
                tick(next_tick_ns / 1e9)
                next_tick_ns += period_ns
        try:
            if kind == "clock":
                tick(ros.seconds(message.clock))
            elif kind == "imu":
                if (alone := imu_pairs.first(message)) is not None:
                    make_imu(alone)
            elif kind == "magnetic_field":
                if (done := imu_pairs.partner(message)) is not None:
                    make_imu(done)
            elif kind == "gnss":
                if (alone := gnss_pairs.first(message)) is not None:
                    make_fix(alone, None)
            elif kind == "gnss_nmea":
                if (done := gnss_pairs.partner(message)) is not None:
                    make_fix(done, message)
            elif kind == "camera_image":
                if (alone := camera_pairs.first(message)) is not None:
                    make_image(alone)
            elif kind == "camera_info":
                if (done := camera_pairs.partner(message)) is not None:
                    make_image(done)
            elif kind == "lidar":
                assert lidar_spec is not None
                hand(ros.lidar_scan(message, lidar_spec.sweep_duration_s, mounts["lidar"]))
            elif kind == "wheels":
                assert wheels is not None
                hand(
                    ros.wheel_odometry(
                        message, wheels.ticks_per_revolution, wheels.radius_m, wheels.track_m
                    )
                )
            elif kind == "odometry_truth":
                truth_rows.append((ros.seconds(message.header.stamp), message))
            elif kind == "plan" and plan is None:
                plan = _plan(message)
        except ros.RosConversionError as error:
            raise BagError(f"{bag}: topic {topic} at log time {log_ns} ns: {error}") from None
    if not clocked and next_tick_ns is not None:
        tick(next_tick_ns / 1e9)
    else:
        flush()
    wall = time.perf_counter() - wall

    track = EstimateTrack(
        np.array([r[0] for r in rows]),
        np.array([r[1] for r in rows]).reshape(-1, 3),
        np.array([r[2] for r in rows]).reshape(-1, 4),
        np.array([r[3] for r in rows], dtype=object),
        np.array([r[4] for r in rows], dtype=float).reshape(-1, 6, 6),
    )
    metrics: dict[str, Metric] = {}
    truth = _truth(truth_rows) if len(truth_rows) >= 2 else None
    if truth is not None:
        metrics.update(localization_metrics(truth, track, plan))
        metrics.update(integrity_metrics(truth, track))
    metrics.update(_rtk_metric(fixes, track, context))
    metrics.update(mode_fractions(np.array(modes)))
    metrics.update(timing_metrics(np.array(update_s)))
    span_s = 0.0 if first_ns is None or last_ns is None else (last_ns - first_ns) / 1e9
    metrics["rtf"] = Metric(
        span_s / wall if wall > 0 else math.nan, "x", "bag time replayed per wall-clock second"
    )
    metrics["estimates"] = Metric(float(len(track)), "count", "estimates written")
    return ReplayResult(track, metrics, truth, np.array(modes))


def write_replay(result: ReplayResult, out_dir: Path, description: dict[str, Any]) -> None:
    """Write a replay's results folder, atomically.

    ``estimate.tum``, ``truth.tum`` (when the bag has ground truth), ``metrics.json`` and
    ``replay.yaml`` (bag, localizer, parameters, topics).
    """
    with atomic_folder(out_dir) as staging:
        track = result.estimate
        write_tum(staging / "estimate.tum", track.time_s, track.position_m, track.quat_wxyz)
        if result.truth is not None:
            result.truth.write_tum(staging / "truth.tum")
        write_metrics(result.metrics, staging / "metrics.json")
        (staging / "replay.yaml").write_text(yaml.safe_dump(description, sort_keys=False))
