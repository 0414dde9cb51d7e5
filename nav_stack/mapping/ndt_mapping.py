"""NDT mapping: scan-to-map registration of successive LiDAR sweeps into a point-cloud map.

The robot does not know its true pose. Mapping starts at the first RTK-fixed estimate of an
embedded GNSS/INS filter; each sweep is then deskewed, seeded by gyro and wheel odometry,
registered to the map built so far, and added to it; the map takes in the sweeps of every
``rebuild_every_m`` of travel, updated only where they land (:mod:`.incremental_map`).

The scan-to-map chain is locally exact but drifts where the orchard gives LiDAR little to hold
on to: rows look alike every tree spacing, so matches slide along the alleys (measured: ~1 %
of the distance), and the chain inherits the heading the filter had at the start (from the
magnetometer, degrees off). The map is therefore georeferenced at the end, as GNSS factors
do in a LIO-SAM graph: first the rigid motion (rotation about all three axes and
translation) that best fits the mapped scan positions to the RTK-fixed positions at the same
times (least squares, Umeyama without scale: the chain's tilt, which it takes from the
filter's attitude at the start and which a consumer IMU's uncalibrated offsets and
cross-axis sensitivity make tenths of a degree, is taken out with its heading), then a
smooth correction of each scan's position by the remaining residuals to RTK
(Gaussian-weighted over ``smoothing_s`` in time), and the map is rebuilt from the scans at
their corrected poses. Its frame is then the survey frame of the vector map and the fixes.
"""

from __future__ import annotations

import numpy as np

from nav_stack.geometry import matrix_to_quat, quat_to_matrix, rotation_fit_2d
from nav_stack.localization.gnss_ins_ekf import GnssInsEkf
from nav_stack.localization.ndt import NdtMatcher, voxel_downsample
from nav_stack.localization.rtk_anchored_scans import RtkAnchoredScans, ScanOdometry
from nav_stack.mapping.incremental_map import IncrementalNdtMap
from nav_stack.messages import LidarScan, NavContext
from nav_stack.registration.icp import rigid_fit

MAPPER_VERSION = 6  # 2: the trellis filter's ground is a local plane; 3: the tilt is fitted;
# 4: the GNSS/INS filter that georeferences the drive gates fixes with its consider terms;
# 5: that filter carries float fixes' correlated error into fixed ones, and believes the
# receiver calibration's factor per fix quality; 6: the calibration's SD grows with the
# reported SD's excess over its open-sky value (two calibration sites)
"""Bump when a change to the mapper (or what it calls) changes the maps it builds: cached
maps are keyed by it."""


class NdtMapper(RtkAnchoredScans):
    """Builds a map from the messages of a drive (feed it with ``update(message)``).

    Args:
        context: The robot's mounts and site.
        voxel_m: NDT voxel edge for registration.
        map_voxel_m: The accumulated cloud keeps one point per voxel of this edge.
        scan_voxel_m: Sweeps are thinned to this for registration.
        max_range_m: Points farther are not used.
        rebuild_every_m: The sweeps since the map was last updated go into it after this much
            travel.
        smoothing_s: Time scale of the RTK correction of the scan positions.
        ekf: A GNSS/INS filter on this ``context`` with its default parameters that its owner
            feeds every message just before the mapper (the mapping drive's own localizer):
            the mapper reads it instead of running a second, identical one. None: the mapper
            runs its own.
    """

    def __init__(
        self,
        context: NavContext,
        voxel_m: float = 1.0,
        map_voxel_m: float = 0.1,
        scan_voxel_m: float = 0.5,
        max_range_m: float = 30.0,
        rebuild_every_m: float = 1.0,
        smoothing_s: float = 3.0,
        ekf: GnssInsEkf | None = None,
    ) -> None:
        self.context = context
        self.voxel_m = voxel_m
        self.map_voxel_m = map_voxel_m
        self.scan_voxel_m = scan_voxel_m
        self.max_range_m = max_range_m
        self.rebuild_every_m = rebuild_every_m
        self.smoothing_s = smoothing_s
        self.scan_points: list[np.ndarray] = []  # each sweep in base_link, thinned
        self.ekf = GnssInsEkf(context) if ekf is None else ekf
        self.feeds_ekf = ekf is None
        self.odometry = ScanOdometry()
        self.initialised = False
        self.map = IncrementalNdtMap(map_voxel_m, voxel_m)
        """The map registered to so far (the sweeps since the last update not in it)."""
        self._pending: list[np.ndarray] = []  # the sweeps since, in the mapping frame
        self.poses: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.scores: list[float] = []
        self.rtk_positions: list[tuple[int, np.ndarray]] = []  # (pose index, RTK position)
        self._matcher: NdtMatcher | None = None
        self._built_at: np.ndarray | None = None

    def _scan(self, scan: LidarScan) -> None:
        if not self.initialised or len(scan.points_m) < 50:
            return
        body = self._body_points(scan, self.max_range_m)
        end = scan.stamp_s + scan.sweep_duration_s
        translation, quat = self.odometry.pose_at(end)
        rotation = quat_to_matrix(quat)
        if self._matcher is not None:
            result = self._matcher.align(
                voxel_downsample(body, self.scan_voxel_m), rotation, translation
            )
            self.scores.append(result.score)
            rotation, translation = result.rotation, result.translation_m
            self.odometry.correct(end, rotation, translation)
        self.poses.append((end, translation.copy(), matrix_to_quat(rotation)))
        estimate = self.ekf.estimate()
        if estimate is not None and estimate.mode == "rtk":
            self.rtk_positions.append((len(self.poses) - 1, estimate.position_m.copy()))
        thinned = voxel_downsample(body, self.map_voxel_m)
        self.scan_points.append(thinned)
        self._pending.append(thinned @ rotation.T + translation)
        moved = self._built_at is None or np.linalg.norm(translation - self._built_at) >= (
            self.rebuild_every_m
        )
        if moved:
            self._rebuild(translation)

    def _rebuild(self, at: np.ndarray) -> None:
        self.map.add(np.vstack(self._pending))
        self._pending = []
        self._matcher = NdtMatcher(self.map.ndt_map)
        self._built_at = at.copy()

    def map_points(self) -> np.ndarray:
        """The map so far in the mapping frame, one point per ``map_voxel_m`` voxel."""
        return voxel_downsample(np.vstack([self.map.points_m, *self._pending]), self.map_voxel_m)

    def georeference(self) -> tuple[np.ndarray, np.ndarray]:
        """Rotation and translation taking the mapping frame to the survey frame.

        Fitted to the RTK-fixed positions over the drive; identity without at least three
        of them spread over a metre. The tilt is fitted only when the drive spans a metre in
        two horizontal directions (a straight line leaves the roll about it free); otherwise
        only the rotation about z is.
        """
        if len(self.rtk_positions) < 3:
            return np.eye(3), np.zeros(3)
        mapped = np.array([self.poses[i][1] for i, _ in self.rtk_positions])
        rtk = np.array([p for _, p in self.rtk_positions])
        if np.ptp(mapped[:, :2], axis=0).max() < 1.0:
            return np.eye(3), np.zeros(3)
        spread = np.linalg.svd(mapped[:, :2] - mapped[:, :2].mean(0), compute_uv=False)
        if spread[1] / np.sqrt(len(mapped)) >= 0.5:  # an area, not a line: tilt is fixed
            return rigid_fit(mapped, rtk)
        rotation = np.eye(3)
        rotation[:2, :2] = rotation_fit_2d(mapped[:, :2], rtk[:, :2])
        translation = rtk.mean(0) - mapped.mean(0) @ rotation.T
        return rotation, translation

    def corrected_poses(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each sweep's pose in the survey frame: the rigid fit, then the RTK correction."""
        fit_r, fit_t = self.georeference()
        poses = [(fit_r @ quat_to_matrix(q), fit_r @ p + fit_t) for _, p, q in self.poses]
        if len(self.rtk_positions) < 3:
            return poses
        times = np.array([t for t, _, _ in self.poses])
        index = np.array([i for i, _ in self.rtk_positions])
        residual = np.array([rtk - poses[i][1] for i, rtk in self.rtk_positions])
        # Gaussian-weighted mean of the residuals around each sweep's time.
        weights = np.exp(-0.5 * ((times[:, None] - times[index][None, :]) / self.smoothing_s) ** 2)
        total = weights.sum(axis=1)
        correction = (weights @ residual) / np.maximum(total, 1e-12)[:, None]
        correction[total < 1e-6] = 0.0
        return [(r, t + c) for (r, t), c in zip(poses, correction, strict=True)]

    def georeferenced_points(self) -> np.ndarray:
        """The map in the survey frame, rebuilt from the sweeps at their corrected poses."""
        if not self.scan_points:
            return np.zeros((0, 3))
        clouds = [
            points @ r.T + t
            for points, (r, t) in zip(self.scan_points, self.corrected_poses(), strict=True)
        ]
        return voxel_downsample(np.vstack(clouds), self.map_voxel_m)
