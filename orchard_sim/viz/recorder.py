"""Recording a run for Rerun, on a ``sim_time`` timeline; or not recording at all.

:class:`NullRecorder` has the same methods and does nothing, so the run loop calls the
recorder unconditionally and a run without Rerun pays nothing. :class:`RerunRecorder` logs:

- ``world/orchard`` (static): the orchard's triangle mesh, coloured by what each face is;
- ``world/vector_map`` (static): the lanes of the map the robot was given;
- ``world/path``: the planned path, when it is planned;
- ``world/truth`` and ``world/estimate``: the true and estimated base_link poses, with
  ``world/<name>_trail/<k>`` line strips of the way so far (10 Hz), a strip per
  :data:`TRAIL_CHUNK_S`, so a long run is not re-logged whole at every point;
- ``world/truth/lidar/points``: LiDAR scans in the sensor frame (every scan, one in N, or
  none: ``lidar``), coloured by what each point hit (class ids and an annotation context)
  or, with ``lidar_colour="intensity"``, by the scan's intensity (matplotlib's turbo over
  0-255; the class ids stay, so hovering a point still names what it hit; a scan without
  intensity, from the ideal LiDAR, keeps the class colours);
- ``world/gnss``: the fixes in the map frame, coloured by fix quality;
- ``world/truth/camera/image``: each camera frame as a ``Pinhole`` at the camera's mount on
  the robot (the frame's extrinsics), so the image sits in 3D, with ``.../tags`` the
  detected tag corners and ids;
- ``errors/...`` and ``state/...`` scalars at 10 Hz: the estimate's lateral, along-track
  and heading error, the true tracking error to the planned path, the speed, the command,
  the localizer's mode (``state/localizer_mode``: its index in :data:`MODES`, and a text
  entry when it changes) and the GNSS fix quality;
- ``metrics/<name>``: every metric of the run as a scalar at the end;

and a default blueprint: the 3D view beside the camera, the errors and the state.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

from nav_stack.geometry import geodetic_to_enu, quat_yaw_rad, wrap_angle
from nav_stack.messages import (
    CameraFrame,
    Extrinsics,
    FixQuality,
    GnssFix,
    LidarScan,
    NavContext,
    PoseEstimate,
)
from nav_stack.perception.apriltag import AprilTagDetector
from nav_stack.planning.path import PlannedPath
from nav_stack.planning.vector_map import VectorMap
from orchard_sim.scoring.navigation import project_on_path
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.mesh import static_mesh

CATEGORY_RGB = {
    -1: (120, 120, 120),
    int(GeomCategory.GROUND): (150, 120, 80),
    int(GeomCategory.ROBOT): (240, 240, 240),
    int(GeomCategory.TREE): (110, 70, 30),
    int(GeomCategory.CANOPY): (60, 160, 60),
    int(GeomCategory.POST): (200, 200, 210),
    int(GeomCategory.WIRE): (230, 230, 120),
    int(GeomCategory.TAG): (255, 255, 255),
    int(GeomCategory.OBSTACLE): (230, 90, 30),
}
FIX_RGB = {
    int(FixQuality.RTK_FIXED): (30, 200, 60),
    int(FixQuality.RTK_FLOAT): (240, 200, 30),
    int(FixQuality.DGPS): (240, 120, 30),
    int(FixQuality.SINGLE): (220, 40, 40),
    int(FixQuality.NONE): (90, 90, 90),
}
TRAIL_PERIOD_S = 0.1
"""Trails and scalars are logged at this period."""

TRAIL_CHUNK_S = 10.0
"""Each trail strip covers this long (the next starts where it ended)."""

INTENSITY_RGB = (255.0 * matplotlib.colormaps["turbo"](np.arange(256))[:, :3]).astype(np.uint8)
"""Colour of each LiDAR intensity 0-255 (matplotlib's turbo, as LiDAR viewers draw it)."""

LIDAR_COLOURS = ("class", "intensity")
"""What LiDAR points are coloured by: what each hit, or the scan's intensity."""

MODES = ("lost", "dead_reckoning", "gnss", "rtk", "lidar", "tag")
"""Localizer modes by their index in ``state/localizer_mode`` (-1: another mode)."""


def lidar_every(option: str) -> int:
    """Scans per logged scan from ``every``, ``1-in-N`` or ``off`` (0: none).

    Raises:
        ValueError: For anything else.
    """
    if option == "every":
        return 1
    if option == "off":
        return 0
    head, _, tail = option.partition("-in-")
    if head == "1" and tail.isdigit() and int(tail) >= 1:
        return int(tail)
    raise ValueError(f"{option!r}: must be every, off or 1-in-N (N a positive integer)")


def colour_by_intensity(option: str) -> bool:
    """Whether ``option`` (one of :data:`LIDAR_COLOURS`) colours LiDAR points by intensity.

    Raises:
        ValueError: For anything else.
    """
    if option not in LIDAR_COLOURS:
        raise ValueError(f"{option!r}: must be {' or '.join(LIDAR_COLOURS)}")
    return option == "intensity"


class NullRecorder:
    """Records nothing (the default)."""

    def start(self, layout: Any, vector_map: VectorMap, geodetic_origin: tuple) -> None:
        """The static scene."""

    def robot(self, context: NavContext, mounts: dict[str, tuple[Extrinsics, Extrinsics]]) -> None:
        """What the robot was given of itself, and each sensor's mount: (believed, true)."""

    def planned(self, time_s: float, path: PlannedPath) -> None:
        """The planned path."""

    def reading(self, time_s: float, name: str, reading: Any, truth: Any) -> None:
        """A sensor reading as delivered, with its truth side channel."""

    def poses(self, time_s: float, truth_state: Any, estimate: PoseEstimate | None) -> None:
        """True and estimated pose at a control period."""

    def command(self, time_s: float, linear_mps: float, angular_radps: float) -> None:
        """The twist sent to the drive at a control period."""

    def metrics(self, time_s: float, metrics: dict[str, Any]) -> None:
        """The run's metrics."""

    def close(self) -> None:
        """Flush and release."""


class RecorderGroup(NullRecorder):
    """Hands every call to each of several recorders in turn (e.g. Rerun and a ROS bag)."""

    def __init__(self, recorders: list[NullRecorder]) -> None:
        self.recorders = recorders

    def start(self, layout: Any, vector_map: VectorMap, geodetic_origin: tuple) -> None:
        """The static scene."""
        for recorder in self.recorders:
            recorder.start(layout, vector_map, geodetic_origin)

    def robot(self, context: NavContext, mounts: dict[str, tuple[Extrinsics, Extrinsics]]) -> None:
        """What the robot was given of itself, and each sensor's mount."""
        for recorder in self.recorders:
            recorder.robot(context, mounts)

    def planned(self, time_s: float, path: PlannedPath) -> None:
        """The planned path."""
        for recorder in self.recorders:
            recorder.planned(time_s, path)

    def reading(self, time_s: float, name: str, reading: Any, truth: Any) -> None:
        """A sensor reading as delivered."""
        for recorder in self.recorders:
            recorder.reading(time_s, name, reading, truth)

    def poses(self, time_s: float, truth_state: Any, estimate: PoseEstimate | None) -> None:
        """True and estimated pose at a control period."""
        for recorder in self.recorders:
            recorder.poses(time_s, truth_state, estimate)

    def command(self, time_s: float, linear_mps: float, angular_radps: float) -> None:
        """The twist sent to the drive."""
        for recorder in self.recorders:
            recorder.command(time_s, linear_mps, angular_radps)

    def metrics(self, time_s: float, metrics: dict[str, Any]) -> None:
        """The run's metrics."""
        for recorder in self.recorders:
            recorder.metrics(time_s, metrics)

    def close(self) -> None:
        """Flush and release each."""
        for recorder in self.recorders:
            recorder.close()


def _colors(categories: np.ndarray, table: dict[int, tuple[int, int, int]]) -> np.ndarray:
    out = np.full((len(categories), 3), 128, dtype=np.uint8)
    for key, rgb in table.items():
        out[categories == key] = rgb
    return out


class RerunRecorder(NullRecorder):
    """Logs a run to a ``.rrd`` file and/or a viewer it spawns.

    Args:
        name: Recording name (the scenario's).
        path: ``.rrd`` file to write.
        spawn: Also start the Rerun viewer and stream to it.
        lidar: Which LiDAR scans to log: ``every``, ``1-in-N`` (the default, one in 20: a
            scan every 2 s at 10 Hz, 7 MB per minute) or ``off``.
        lidar_colour: ``class`` (what each point hit) or ``intensity``.

    Raises:
        ValueError: For a ``lidar`` or ``lidar_colour`` that is none of those.
    """

    def __init__(
        self,
        name: str,
        path: str | Path | None = None,
        spawn: bool = False,
        lidar: str = "1-in-20",
        lidar_colour: str = "class",
    ) -> None:
        import rerun as rr
        import rerun.blueprint as rrb

        self._lidar_every = lidar_every(lidar)
        self._by_intensity = colour_by_intensity(lidar_colour)
        self.rr = rr
        # To a file alone, chunks are cut every 5 s of wall time (or 8 MB), not 0.2 s: each
        # chunk carries its own schema, and at 0.2 s that overhead was 40 % of a recording.
        batching = (
            rr.ChunkBatcherConfig(flush_tick=5.0, flush_num_bytes=8 << 20)
            if path is not None and not spawn
            else None
        )
        self.rec = rr.RecordingStream("orchard-sim", recording_id=name, batcher_config=batching)
        if path is not None and spawn:
            self.rec.set_sinks(rr.FileSink(str(path)), rr.GrpcSink())
            rr.spawn(connect=False)
        elif path is not None:
            self.rec.save(str(path))
        elif spawn:
            self.rec.spawn()
        self.rec.send_blueprint(
            rrb.Blueprint(
                rrb.Horizontal(
                    rrb.Spatial3DView(origin="/world", name="orchard"),
                    rrb.Vertical(
                        rrb.Spatial2DView(origin="/world/truth/camera/image", name="camera"),
                        rrb.TimeSeriesView(origin="/errors", name="errors"),
                        rrb.TimeSeriesView(origin="/state", name="state"),
                    ),
                    column_shares=[3, 2],
                ),
                collapse_panels=True,
            )
        )
        self._origin: tuple = (0.0, 0.0, 0.0)
        self._trail: dict[str, list[np.ndarray]] = {"truth": [], "estimate": []}
        self._chunk: dict[str, int] = {"truth": 0, "estimate": 0}
        self._last_trail_s = -np.inf
        self._detector: Any = None
        self._tag_size_m = 0.16
        self._scans = 0
        self._path: PlannedPath | None = None
        self._mode = ""

    def _time(self, time_s: float) -> None:
        self.rec.set_time("sim_time", duration=float(time_s))

    def start(self, layout: Any, vector_map: VectorMap, geodetic_origin: tuple) -> None:
        """Log the orchard mesh and the vector map as static entities."""
        rr = self.rr
        self._origin = geodetic_origin
        self._tag_size_m = layout.config.tags.size_m
        scene = static_mesh(layout)
        mesh = scene.mesh
        face_rgb = _colors(scene.face_category, CATEGORY_RGB)
        # Per-vertex colours from the faces (a vertex takes the colour of its last face).
        vertex_rgb = np.zeros((len(mesh.vertices), 3), dtype=np.uint8)
        vertex_rgb[mesh.faces.reshape(-1)] = np.repeat(face_rgb, 3, axis=0)
        self.rec.log(
            "world/truth/lidar/points",
            rr.AnnotationContext(
                [
                    (key, GeomCategory(key).name.lower(), rgb)
                    for key, rgb in CATEGORY_RGB.items()
                    if key >= 0
                ]
            ),
            static=True,
        )
        self.rec.log(
            "world/orchard",
            rr.Mesh3D(
                vertex_positions=mesh.vertices.astype(np.float32),
                triangle_indices=mesh.faces.astype(np.uint32),
                vertex_colors=vertex_rgb,
            ),
            static=True,
        )
        strips = []
        for alley in range(vector_map.n_alleys):
            xy, _ = vector_map.lane_polyline(vector_map.alley_lanes(alley, True))
            strips.append(np.column_stack([xy, np.zeros(len(xy))]))
        uturns = np.flatnonzero(vector_map.lane_kind == "uturn")
        starts = vector_map.node_xy(vector_map.lane_bnid[uturns])
        ends = vector_map.node_xy(vector_map.lane_fnid[uturns])
        segments = [np.array([[*a, 0.0], [*b, 0.0]]) for a, b in zip(starts, ends, strict=True)]
        self.rec.log(
            "world/vector_map/alleys", rr.LineStrips3D(strips, colors=(80, 160, 255)), static=True
        )
        if segments:
            self.rec.log(
                "world/vector_map/uturns",
                rr.LineStrips3D(segments, colors=(80, 160, 255, 90)),
                static=True,
            )

    def planned(self, time_s: float, path: PlannedPath) -> None:
        """Log the planned path."""
        self._time(time_s)
        self._path = path
        xyz = np.column_stack([path.points_xy_m, np.full(len(path.points_xy_m), 0.05)])
        self.rec.log("world/path", self.rr.LineStrips3D([xyz], colors=(255, 140, 0)))

    def reading(self, time_s: float, name: str, reading: Any, truth: Any) -> None:
        """Log a LiDAR scan, a GNSS fix or a camera frame (others are not drawn)."""
        rr = self.rr
        self._time(reading.stamp_s)
        if isinstance(reading, LidarScan):
            self._scans += 1
            if self._lidar_every == 0 or (self._scans - 1) % self._lidar_every:
                return
            category = getattr(truth, "category", None)
            ext = reading.extrinsics
            self.rec.log(
                "world/truth/lidar",
                rr.Transform3D(
                    translation=ext.translation_m,
                    quaternion=rr.Quaternion(xyzw=np.roll(ext.quat_wxyz, -1)),
                ),
            )
            points = np.asarray(reading.points_m, dtype=np.float32)
            colours: Any = None if category is not None else (200, 200, 200)
            if self._by_intensity and reading.intensity is not None:
                colours = INTENSITY_RGB[reading.intensity]
            class_ids = None if category is None else np.asarray(category, dtype=np.uint16)
            self.rec.log(
                "world/truth/lidar/points",
                rr.Points3D(points, class_ids=class_ids, colors=colours, radii=0.02),
            )
        elif isinstance(reading, GnssFix):
            self.rec.log("state/gnss_quality", rr.Scalars(float(int(reading.quality))))
            if reading.quality == FixQuality.NONE:
                return
            enu = geodetic_to_enu(
                reading.latitude_deg, reading.longitude_deg, reading.height_m, self._origin
            )
            self.rec.log(
                "world/gnss",
                rr.Points3D(
                    [enu], colors=[FIX_RGB.get(int(reading.quality), (90, 90, 90))], radii=0.05
                ),
            )
        elif isinstance(reading, CameraFrame):
            if self._detector is None:
                self._detector = AprilTagDetector(self._tag_size_m)
            ext, k = reading.extrinsics, reading.intrinsics
            self.rec.log(
                "world/truth/camera",
                rr.Transform3D(
                    translation=ext.translation_m,
                    quaternion=rr.Quaternion(xyzw=np.roll(ext.quat_wxyz, -1)),
                ),
            )
            self.rec.log(
                "world/truth/camera/image",
                rr.Pinhole(
                    focal_length=[k.fx_px, k.fy_px],
                    principal_point=[k.cx_px, k.cy_px],
                    width=k.width_px,
                    height=k.height_px,
                    camera_xyz=rr.ViewCoordinates.RDF,  # the optical frame
                ),
            )
            self.rec.log("world/truth/camera/image", rr.Image(reading.image_rgb))
            detections = self._detector.detect(reading)
            strips = [np.vstack([d.corners_px, d.corners_px[:1]]) for d in detections]
            self.rec.log(
                "world/truth/camera/image/tags",
                rr.LineStrips2D(
                    strips, labels=[str(d.tag_id) for d in detections], colors=(255, 0, 255)
                ),
            )

    def poses(self, time_s: float, truth_state: Any, estimate: PoseEstimate | None) -> None:
        """Log the true and estimated poses, and their trails every 0.1 s."""
        rr = self.rr
        self._time(time_s)
        entries = [("truth", truth_state.position_m, truth_state.quat_wxyz)]
        if estimate is not None:
            entries.append(("estimate", estimate.position_m, estimate.quat_wxyz))
        for name, position, quat in entries:
            self.rec.log(
                f"world/{name}",
                rr.Transform3D(
                    translation=position, quaternion=rr.Quaternion(xyzw=np.roll(quat, -1))
                ),
            )
        if time_s - self._last_trail_s < TRAIL_PERIOD_S:
            return
        self._last_trail_s = time_s
        for name, position, _ in entries:
            self._extend_trail(name, time_s, np.array(position, dtype=float))
        self._log_state(truth_state, estimate)

    def _extend_trail(self, name: str, time_s: float, position: np.ndarray) -> None:
        """Add a point to ``name``'s trail strip of this chunk (a new strip each chunk)."""
        trail = self._trail[name]
        chunk = int(time_s // TRAIL_CHUNK_S)
        if chunk != self._chunk[name]:
            self._chunk[name] = chunk
            self._trail[name] = trail = trail[-1:]  # the new strip starts where one ended
        trail.append(position)
        color = (255, 255, 255) if name == "truth" else (255, 60, 60)
        self.rec.log(
            f"world/{name}_trail/{chunk}", self.rr.LineStrips3D([np.array(trail)], colors=color)
        )

    def _log_state(self, truth: Any, estimate: PoseEstimate | None) -> None:
        """The error and state scalars (10 Hz)."""
        rr = self.rr
        speed = float(np.linalg.norm(np.asarray(truth.linear_velocity_mps)[:2]))
        self.rec.log("state/speed_mps", rr.Scalars(speed))
        xy = np.asarray(truth.position_m, dtype=float)[:2]
        if self._path is not None:
            _, lateral, _ = project_on_path(self._path, xy[None])
            self.rec.log("errors/tracking_lateral_cm", rr.Scalars(100.0 * float(lateral[0])))
        if estimate is None:
            return
        yaw = float(quat_yaw_rad(np.asarray(truth.quat_wxyz)))
        error = np.asarray(estimate.position_m, dtype=float)[:2] - xy
        along = error[0] * np.cos(yaw) + error[1] * np.sin(yaw)
        across = -error[0] * np.sin(yaw) + error[1] * np.cos(yaw)
        heading = np.degrees(wrap_angle(estimate.yaw_rad - yaw))
        self.rec.log("errors/loc_lateral_cm", rr.Scalars(100.0 * float(across)))
        self.rec.log("errors/loc_along_track_cm", rr.Scalars(100.0 * float(along)))
        self.rec.log("errors/loc_heading_deg", rr.Scalars(float(heading)))
        mode = estimate.mode
        index = MODES.index(mode) if mode in MODES else -1
        self.rec.log("state/localizer_mode", rr.Scalars(float(index)))
        if mode != self._mode:
            self._mode = mode
            self.rec.log("state/localizer_mode_changes", rr.TextLog(f"localizer mode: {mode}"))

    def command(self, time_s: float, linear_mps: float, angular_radps: float) -> None:
        """Log the command, at the trails' 10 Hz."""
        if time_s != self._last_trail_s:
            return  # between trail periods
        self.rec.log("state/command_linear_mps", self.rr.Scalars(float(linear_mps)))
        self.rec.log("state/command_angular_radps", self.rr.Scalars(float(angular_radps)))

    def metrics(self, time_s: float, metrics: dict[str, Any]) -> None:
        """Log every finite metric as a scalar at the end of the run."""
        self._time(time_s)
        for name, metric in metrics.items():
            value = float(metric.value)
            if np.isfinite(value):
                self.rec.log(f"metrics/{name}", self.rr.Scalars(value))

    def close(self) -> None:
        """Flush to the sinks."""
        self.rec.flush()
        self.rec.disconnect()
