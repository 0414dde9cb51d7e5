"""Recording a run for Rerun, on a ``sim_time`` timeline; or not recording at all.

:class:`NullRecorder` has the same methods and does nothing, so the run loop calls the
recorder unconditionally and a run without Rerun pays nothing. :class:`RerunRecorder` logs:

- ``world/orchard`` (static): the orchard's triangle mesh, coloured by what each face is;
- ``world/vector_map`` (static): the lanes of the map the robot was given;
- ``world/path``: the planned path, when it is planned;
- ``world/truth`` and ``world/estimate``: the true and estimated base_link poses, with
  ``.../trail`` line strips of the way so far (10 Hz);
- ``world/truth/lidar``: each LiDAR scan in the sensor frame, coloured by what it hit;
- ``world/gnss``: the fixes in the map frame, coloured by fix quality;
- ``camera/image`` and ``camera/tags``: each camera frame with the detected tag corners
  and ids;
- ``metrics/<name>``: every metric of the run as a scalar at the end.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from nav_stack.geometry import geodetic_to_enu
from nav_stack.messages import CameraFrame, FixQuality, GnssFix, LidarScan, PoseEstimate
from nav_stack.perception.apriltag import AprilTagDetector
from nav_stack.planning.path import PlannedPath
from nav_stack.planning.vector_map import VectorMap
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


class NullRecorder:
    """Records nothing (the default)."""

    def start(self, layout: Any, vector_map: VectorMap, geodetic_origin: tuple) -> None:
        """The static scene."""

    def planned(self, time_s: float, path: PlannedPath) -> None:
        """The planned path."""

    def reading(self, time_s: float, name: str, reading: Any, truth: Any) -> None:
        """A sensor reading as delivered, with its truth side channel."""

    def poses(self, time_s: float, truth_state: Any, estimate: PoseEstimate | None) -> None:
        """True and estimated pose at a control period."""

    def metrics(self, time_s: float, metrics: dict[str, Any]) -> None:
        """The run's metrics."""

    def close(self) -> None:
        """Flush and release."""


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
    """

    def __init__(self, name: str, path: str | Path | None = None, spawn: bool = False) -> None:
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream("orchard-sim", recording_id=name)
        if path is not None and spawn:
            self.rec.set_sinks(rr.FileSink(str(path)), rr.GrpcSink())
            rr.spawn(connect=False)
        elif path is not None:
            self.rec.save(str(path))
        elif spawn:
            self.rec.spawn()
        self._origin: tuple = (0.0, 0.0, 0.0)
        self._trail: dict[str, list[np.ndarray]] = {"truth": [], "estimate": []}
        self._last_trail_s = -np.inf
        self._detector: Any = None
        self._tag_size_m = 0.16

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
        xyz = np.column_stack([path.points_xy_m, np.full(len(path.points_xy_m), 0.05)])
        self.rec.log("world/path", self.rr.LineStrips3D([xyz], colors=(255, 140, 0)))

    def reading(self, time_s: float, name: str, reading: Any, truth: Any) -> None:
        """Log a LiDAR scan, a GNSS fix or a camera frame (others are not drawn)."""
        rr = self.rr
        self._time(reading.stamp_s)
        if isinstance(reading, LidarScan):
            category = getattr(truth, "category", None)
            colors = (
                _colors(np.asarray(category), CATEGORY_RGB)
                if category is not None
                else (200, 200, 200)
            )
            ext = reading.extrinsics
            self.rec.log(
                "world/truth/lidar",
                rr.Transform3D(
                    translation=ext.translation_m,
                    quaternion=rr.Quaternion(xyzw=np.roll(ext.quat_wxyz, -1)),
                ),
            )
            self.rec.log(
                "world/truth/lidar/points",
                rr.Points3D(reading.points_m, colors=colors, radii=0.02),
            )
        elif isinstance(reading, GnssFix) and reading.quality != FixQuality.NONE:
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
            self.rec.log("camera/image", rr.Image(reading.image_rgb))
            detections = self._detector.detect(reading)
            strips = [np.vstack([d.corners_px, d.corners_px[:1]]) for d in detections]
            self.rec.log(
                "camera/tags",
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
        if time_s - self._last_trail_s >= TRAIL_PERIOD_S:
            self._last_trail_s = time_s
            for name, position, _ in entries:
                trail = self._trail[name]
                trail.append(np.array(position, dtype=float))
                color = (255, 255, 255) if name == "truth" else (255, 60, 60)
                self.rec.log(
                    f"world/{name}_trail", rr.LineStrips3D([np.array(trail)], colors=color)
                )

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
