"""NDT localisation on a prior map, initialised (and rescued) by RTK, as in the NDT study.

Between scans the pose is carried forward by the gyro and the wheels; at each LiDAR sweep the
scan is deskewed with them, thinned, and registered to the map by NDT from that guess. The
map frame is the survey frame, so the first guess comes from RTK: an embedded
:class:`GnssInsEkf` turns the fixes (latitude, longitude) into a map-frame pose, as the study
initialised its NDT from RTK.

- ``ndt`` (RTK + NDT): when a match scores below ``min_score`` the localizer declares itself
  lost and re-initialises from the latest RTK-fixed estimate (the study's cure for "robot
  abduction"); while it cannot, the estimate is the GNSS/INS one (mode ``rtk``/``gnss``) or
  odometry (``dead_reckoning``), and with nothing it says ``lost``.
- ``ndt_only``: initialised once from RTK, then NDT and odometry alone; a failed match is
  reported as ``lost`` and never rescued.

Modes: ``lidar`` (the last match held), ``rtk`` / ``gnss`` / ``dead_reckoning`` (NDT lost,
what carries the estimate), ``lost``.
"""

from __future__ import annotations

import numpy as np

from nav_stack.geometry import quat_to_matrix
from nav_stack.localization.gnss_ins_ekf import GnssInsEkf
from nav_stack.localization.ndt import NdtMap, NdtMatcher, voxel_downsample
from nav_stack.localization.rtk_anchored_scans import RtkAnchoredScans, ScanOdometry
from nav_stack.mapping.pcd import read_pcd
from nav_stack.messages import LidarScan, NavContext, PoseEstimate


class NdtLocalizer(RtkAnchoredScans):
    """RTK-initialised NDT localisation on a prior map (see the module docstring).

    Args:
        context: The robot's mounts and site.
        map_path: The prior map, a PCD file (e.g. the trellis map of ``orchard-sim map``).
        voxel_m: NDT voxel edge.
        scan_voxel_m: Scans are thinned to one point per voxel of this edge.
        max_range_m: Scan points beyond this are dropped.
        min_score: A match scoring less (likelihood per point) is a failure.
        max_correction_m: A match moving the guess more than this is a failure.
        rescue_with_rtk: Re-initialise from RTK after a failure (``ndt``) or not (``ndt_only``).
        z_roll_pitch_weight: Prior weight holding z (1/m²), roll and pitch (1/rad²) to the
            odometry's guess, per scan point: a trellis map constrains them weakly.
    """

    name = "ndt"
    uses_ground_truth = False
    needs_map = True

    def __init__(
        self,
        context: NavContext,
        map_path: str | None = None,
        voxel_m: float = 1.0,
        scan_voxel_m: float = 0.6,
        max_range_m: float = 40.0,
        min_score: float = 0.15,
        max_correction_m: float = 1.0,
        rescue_with_rtk: bool = True,
        z_roll_pitch_weight: float = 0.0,
    ) -> None:
        if map_path is None:
            raise ValueError("map_path: the NDT localizer needs a prior map (a PCD file)")
        self.context = context
        self.map_path = map_path
        self.matcher = NdtMatcher(NdtMap.from_points(read_pcd(map_path), voxel_m))
        self.scan_voxel_m = scan_voxel_m
        self.max_range_m = max_range_m
        self.min_score = min_score
        self.max_correction_m = max_correction_m
        self.rescue_with_rtk = rescue_with_rtk
        self.z_roll_pitch_weight = z_roll_pitch_weight
        self.reset()

    def reset(self) -> None:
        """Unaligned, no map pose."""
        self.ekf = GnssInsEkf(self.context)
        self.odometry = ScanOdometry()
        self.initialised = False
        self.matched = False
        self.ever_initialised = False
        self.last_score = 0.0
        self.matches = 0
        self.failures = 0
        self.reinitialisations = 0

    def _try_initialise(self) -> None:
        if not (self.rescue_with_rtk or not self.ever_initialised):
            return
        if not self._rtk_start():
            return
        self.matched = False
        if self.ever_initialised:
            self.reinitialisations += 1
        self.ever_initialised = True

    def _scan(self, scan: LidarScan) -> None:
        if not self.initialised or len(scan.points_m) < 50:
            return
        points = voxel_downsample(self._body_points(scan, self.max_range_m), self.scan_voxel_m)
        end = scan.stamp_s + scan.sweep_duration_s
        guess_t, guess_q = self.odometry.pose_at(end)
        guess_r = quat_to_matrix(guess_q)
        weight = self.z_roll_pitch_weight * len(points)
        prior = np.array([0.0, 0.0, weight, weight, weight, 0.0]) if weight > 0 else None
        result = self.matcher.align(points, guess_r, guess_t, prior)
        self.last_score = result.score
        correction = float(np.linalg.norm(result.translation_m - guess_t))
        if result.score < self.min_score or correction > self.max_correction_m:
            self.failures += 1
            self.matched = False
            self.initialised = False  # lost: rescued from RTK when allowed
            return
        self.matches += 1
        self.matched = True
        self.odometry.correct(end, result.rotation, result.translation_m)

    def estimate(self) -> PoseEstimate | None:
        """The NDT pose (carried by odometry since the last sweep), or the fallback's."""
        if self.initialised:
            cov = np.diag([0.02**2] * 3 + [np.radians(0.5) ** 2] * 3)
            return PoseEstimate(
                float(self.odometry.stamp_s),
                self.odometry.position_m.copy(),
                self.odometry.quat_wxyz.copy(),
                cov,
                self.mode,
            )
        if self.rescue_with_rtk:
            fallback = self.ekf.estimate()
            if fallback is not None:
                return PoseEstimate(
                    fallback.stamp_s,
                    fallback.position_m,
                    fallback.quat_wxyz,
                    fallback.covariance,
                    self.mode,
                    fallback.linear_velocity_mps,
                )
        return None

    @property
    def mode(self) -> str:
        """``lidar``, ``rtk``, ``gnss``, ``dead_reckoning`` or ``lost``."""
        if self.initialised:
            return "lidar" if self.matched or self.matches == 0 else "dead_reckoning"
        if self.rescue_with_rtk:
            return self.ekf.mode
        return "lost"


class NdtOnlyLocalizer(NdtLocalizer):
    """NDT initialised once from RTK, never rescued (the study's "NDT" arm).

    Parameters as :class:`NdtLocalizer`, without ``rescue_with_rtk``.
    """

    name = "ndt_only"

    def __init__(
        self,
        context: NavContext,
        map_path: str | None = None,
        voxel_m: float = 1.0,
        scan_voxel_m: float = 0.6,
        max_range_m: float = 40.0,
        min_score: float = 0.15,
        max_correction_m: float = 1.0,
        z_roll_pitch_weight: float = 0.0,
    ) -> None:
        super().__init__(
            context,
            map_path,
            voxel_m,
            scan_voxel_m,
            max_range_m,
            min_score,
            max_correction_m,
            False,
            z_roll_pitch_weight,
        )
