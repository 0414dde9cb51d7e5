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

What an estimate claims (its mode and covariance) follows what it rests on:

- ``lidar`` while a match was accepted within ``match_timeout_s``: the covariance is the
  map's georeferencing error ``map_sd_m`` (a map built on RTK carries that day's RTK error),
  a match's own ``match_sd_m``, and the odometry's drift since the match;
- ``rtk`` from an RTK (re-)initialisation until the first match;
- ``dead_reckoning`` when no match was accepted within ``match_timeout_s`` (sweeps with too
  few points, matches refused): odometry alone, its sigma growing by
  ``odometry_drift_per_m`` of the distance travelled, until it passes ``lost_sigma_m``;
  then ``ndt`` falls back to the embedded GNSS/INS filter and re-initialises from RTK, and
  ``ndt_only`` says ``lost``.
- ``lost`` while the IMU is silent (:attr:`GnssInsEkf.imu_silent`: no sample, or frozen
  repeats, for ``imu_timeout_s``): nothing carries the pose between sweeps or deskews them.
- A refused match (score, correction): ``ndt`` re-initialises from RTK at once, as the study
  does; ``ndt_only`` is lost for good. ``ndt`` without a match lately re-initialises from RTK
  as soon as the filter is RTK-fixed.
- ``ndt`` checks its pose against every RTK fix, fixed or float: while a fix is outside the
  99.9 % region of the two (the fix's SD as the filter believes it, ``GnssInsEkf.believed_sd_m``),
  the stated covariance covers the disagreement; held for ``rtk_disagreement_s`` by such
  fixes (the robot was moved, or NDT locked onto the next tree of a periodic row), the pose
  moves onto the fix (mode ``rtk``, or ``gnss`` for a float fix) for the next match to take
  up. A float fix within ``float_settle_s`` of the receiver's carrier solution beginning
  only doubts: just after corrections return a float solution sits metres off for seconds
  while reporting decimetres, and moving a good match onto it put the estimate 2.8 m off.
  If the first match after a move takes it most of the way back, the fix was the wrong one
  (a wrong integer ambiguity, a reflected satellite) and fixes are not believed over NDT
  for ``rtk_distrust_s``.
"""

from __future__ import annotations

import numpy as np

from nav_stack.geometry import geodetic_to_enu, quat_to_matrix
from nav_stack.localization.gnss_ins_ekf import GATE_CHI2_2DOF, GnssInsEkf
from nav_stack.localization.ndt import NdtMap, NdtMatcher, voxel_downsample
from nav_stack.localization.rtk_anchored_scans import RtkAnchoredScans, ScanOdometry
from nav_stack.mapping.pcd import read_pcd
from nav_stack.messages import FixQuality, GnssFix, LidarScan, NavContext, PoseEstimate
from nav_stack.params import require_positive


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
        min_points: A sweep with fewer points (after the range cut) is not matched.
        match_timeout_s: A match older than this no longer holds the mode ``lidar``.
        map_sd_m: SD per horizontal axis of the map's georeferencing (its RTK day's error).
        match_sd_m: SD per axis of a match on the map.
        odometry_drift_per_m: Growth of the sigma per metre driven without a match.
        lost_sigma_m: Horizontal sigma beyond which odometry alone is lost.
        rtk_disagreement_s: How long NDT and RTK-fixed fixes must disagree before RTK is
            believed.
        rtk_distrust_s: How long RTK is not believed over NDT after the first match from a
            fix moved the pose back (the fix was wrong).
        float_settle_s: A float fix moves the pose only once the receiver has held a
            carrier solution (float or fixed) this long; before, it only doubts.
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
        min_points: int = 50,
        match_timeout_s: float = 0.35,
        map_sd_m: float = 0.05,
        match_sd_m: float = 0.02,
        odometry_drift_per_m: float = 0.03,
        lost_sigma_m: float = 1.0,
        rtk_disagreement_s: float = 0.5,
        rtk_distrust_s: float = 10.0,
        float_settle_s: float = 10.0,
    ) -> None:
        require_positive(
            float_settle_s=float_settle_s,
            match_timeout_s=match_timeout_s,
            map_sd_m=map_sd_m,
            match_sd_m=match_sd_m,
            odometry_drift_per_m=odometry_drift_per_m,
            lost_sigma_m=lost_sigma_m,
            rtk_disagreement_s=rtk_disagreement_s,
            rtk_distrust_s=rtk_distrust_s,
        )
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
        self.min_points = min_points
        self.match_timeout_s = match_timeout_s
        self.map_sd_m = map_sd_m
        self.match_sd_m = match_sd_m
        self.odometry_drift_per_m = odometry_drift_per_m
        self.lost_sigma_m = lost_sigma_m
        self.rtk_disagreement_s = rtk_disagreement_s
        self.rtk_distrust_s = rtk_distrust_s
        self.float_settle_s = float_settle_s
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
        self.anchor = "rtk"  # what the pose was last put on: an RTK fix or a match
        self.anchor_s = -np.inf
        self.anchor_var_m2 = 0.0  # horizontal variance per axis when anchored
        self._anchor_travel_m = 0.0
        self._disagree_since_s: float | None = None
        self._disagreement_var_m2 = 0.0
        self._jump_m: np.ndarray | None = None  # the last move onto an RTK fix
        self._distrust_rtk_until_s = -np.inf
        self._carrier_since_s: float | None = None  # the receiver's carrier solution began

    def _try_initialise(self) -> None:
        if not (self.rescue_with_rtk or not self.ever_initialised):
            return
        if not self._rtk_start():
            return
        fix = self.ekf.estimate()
        assert fix is not None  # _rtk_start had an RTK-fixed estimate
        self.matched = False
        self._anchor("rtk", fix.stamp_s, float(max(fix.covariance[0, 0], fix.covariance[1, 1])))
        self._disagree_since_s = None
        self._disagreement_var_m2 = 0.0
        if self.ever_initialised:
            self.reinitialisations += 1
        self.ever_initialised = True

    def _anchor(self, what: str, stamp_s: float, variance_m2: float) -> None:
        self.anchor, self.anchor_s, self.anchor_var_m2 = what, stamp_s, variance_m2
        self._anchor_travel_m = self.odometry.travel_m

    def _lose(self) -> None:
        """NDT no longer knows where it is: RTK re-initialises it when allowed."""
        self.matched = False
        self.initialised = False

    def _scan(self, scan: LidarScan) -> None:
        if not self.initialised:
            return
        body = self._body_points(scan, self.max_range_m)
        if len(body) < self.min_points:
            self.matched = False  # nothing to match: odometry carries the pose
            return
        points = voxel_downsample(body, self.scan_voxel_m)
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
            self._lose()  # ndt: re-initialised from RTK, the study's cure; ndt_only: lost
            return
        if self._jump_m is not None:
            # The first match after believing RTK over NDT: if it moves back most of the way,
            # the map was right and the fix wrong (a wrong integer ambiguity): distrust RTK.
            back = -(result.translation_m - guess_t)[:2]
            if float(back @ self._jump_m) > 0.5 * float(self._jump_m @ self._jump_m):
                self._distrust_rtk_until_s = end + self.rtk_distrust_s
            self._jump_m = None
        self.matches += 1
        self.matched = True
        self.odometry.correct(end, result.rotation, result.translation_m)
        self._anchor("lidar", end, self.map_sd_m**2 + self.match_sd_m**2)

    def update(self, message: object) -> None:
        """As :class:`RtkAnchoredScans`, then the integrity checks (module docstring)."""
        super().update(message)
        if not self.initialised or self.ekf.last_was_repeat:
            return
        if self._horizontal_var_m2(disagreement=False) > self.lost_sigma_m**2:
            if self.rescue_with_rtk:
                self._lose()
            return
        if self.rescue_with_rtk and isinstance(message, GnssFix):
            self._check_against(message)
        if self.rescue_with_rtk and not self._held():
            fallback = self.ekf.estimate()
            if fallback is not None and fallback.mode == "rtk":
                self._lose()  # no match lately, RTK at hand: take it

    def _horizontal_var_m2(self, disagreement: bool = True) -> float:
        """Per-axis horizontal variance: the anchor's, the drift since, an RTK disagreement."""
        drift = self.odometry_drift_per_m * (self.odometry.travel_m - self._anchor_travel_m)
        return self.anchor_var_m2 + drift**2 + (self._disagreement_var_m2 if disagreement else 0)

    def _held(self) -> bool:
        """Whether the anchor still holds the mode (a match or an RTK start, recently)."""
        return self.odometry.stamp_s - self.anchor_s <= self.match_timeout_s

    def _check_against(self, fix: GnssFix) -> None:
        """An RTK fix that NDT's pose does not explain: believe it once it persists."""
        carrier = (FixQuality.RTK_FIXED, FixQuality.RTK_FLOAT)
        if fix.quality not in carrier:
            self._carrier_since_s = None  # no carrier solution: the next float starts over
            return
        if self._carrier_since_s is None:
            self._carrier_since_s = fix.stamp_s
        if fix.stamp_s < self._distrust_rtk_until_s:
            return
        enu = geodetic_to_enu(
            fix.latitude_deg, fix.longitude_deg, fix.height_m, self.context.geodetic_origin
        )
        lever = quat_to_matrix(self.odometry.quat_wxyz) @ self.ekf.lever_arm_m
        off = (enu - lever - self.odometry.position_m)[:2]
        fix_var = float(np.max(self.ekf.believed_sd_m(fix.quality, fix.sigma_enu_m)[:2])) ** 2
        var = self._horizontal_var_m2(disagreement=False) + fix_var + self.ekf.lever_arm_sd_m**2
        if not np.all(np.isfinite(off)):
            return
        if float(off @ off) / var <= GATE_CHI2_2DOF:
            # It agrees; it settles a dispute only if it could have seen one that large.
            if (
                var * GATE_CHI2_2DOF < 2.0 * self._disagreement_var_m2
                or not self._disagreement_var_m2
            ):
                self._disagree_since_s = None
                self._disagreement_var_m2 = 0.0
            return
        # Until it is resolved, the estimate vouches for no less than the disagreement.
        self._disagreement_var_m2 = 0.5 * float(off @ off)
        if fix.quality != FixQuality.RTK_FIXED and (
            self._carrier_since_s is None
            or fix.stamp_s - self._carrier_since_s < self.float_settle_s
        ):
            # A float solution converges over its first seconds: just after corrections
            # return it sits metres off while reporting decimetres. It may doubt a match
            # then, not move it.
            return
        if self._disagree_since_s is None:
            self._disagree_since_s = fix.stamp_s
        if fix.stamp_s - self._disagree_since_s < self.rtk_disagreement_s:
            return
        # The robot was moved, or NDT locked onto the next tree of a periodic row.
        self.failures += 1
        self.reinitialisations += 1
        self._jump_m = off.copy()
        self.odometry.shift(np.array([off[0], off[1], 0.0]))
        self.matched = False
        self._disagree_since_s = None
        self._disagreement_var_m2 = 0.0
        self._anchor("rtk" if fix.quality == FixQuality.RTK_FIXED else "gnss", fix.stamp_s, fix_var)

    def estimate(self) -> PoseEstimate | None:
        """The NDT pose (carried by odometry since the last sweep), or the fallback's."""
        if self.initialised:
            cov = np.diag([self._horizontal_var_m2()] * 2 + [0.05**2] + [np.radians(0.5) ** 2] * 3)
            # Without IMU samples the odometry's time stands still; the estimate is lost now.
            stamp_s = self.ekf.latest_stamp_s if self.ekf.imu_silent else self.odometry.stamp_s
            return PoseEstimate(
                float(stamp_s),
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
        """``lidar``, ``rtk``, ``gnss``, ``dead_reckoning`` or ``lost`` (module docstring)."""
        if self.initialised:
            if self.ekf.imu_silent:
                return "lost"  # nothing carries the pose between sweeps, nor deskews them
            if self._held():
                return self.anchor
            if self._horizontal_var_m2(disagreement=False) > self.lost_sigma_m**2:
                return "lost"
            return "dead_reckoning"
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
        min_points: int = 50,
        match_timeout_s: float = 0.35,
        map_sd_m: float = 0.05,
        match_sd_m: float = 0.02,
        odometry_drift_per_m: float = 0.03,
        lost_sigma_m: float = 1.0,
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
            min_points,
            match_timeout_s,
            map_sd_m,
            match_sd_m,
            odometry_drift_per_m,
            lost_sigma_m,
        )
