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

from collections import deque
from typing import Any

import numpy as np

from nav_stack.geometry import quat_from_rotvec, quat_multiply, quat_to_matrix
from nav_stack.localization.deskew import deskew
from nav_stack.localization.gnss_ins_ekf import GnssInsEkf
from nav_stack.localization.ndt import NdtMap, NdtMatcher, voxel_downsample
from nav_stack.mapping.pcd import read_pcd
from nav_stack.messages import ImuSample, LidarScan, NavContext, PoseEstimate, WheelOdometry


def matrix_to_quat(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    quat = np.array(q, dtype=float)
    return quat / np.linalg.norm(quat) * (1.0 if quat[0] >= 0 else -1.0)


class ScanOdometry:
    """The pose carried between scans by the gyro and the wheels' forward speed."""

    def __init__(self) -> None:
        self.position_m = np.zeros(3)
        self.quat_wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        self.speed_mps = 0.0
        self.stamp_s = -np.inf
        self._last_wheels: WheelOdometry | None = None
        self.imu: deque[ImuSample] = deque(maxlen=60)
        self.history: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=200)

    def set(self, position_m: np.ndarray, quat_wxyz: np.ndarray, stamp_s: float) -> None:
        """Put the pose (after a match or an initialisation)."""
        self.position_m = np.array(position_m, dtype=float)
        self.quat_wxyz = np.array(quat_wxyz, dtype=float)
        self.stamp_s = max(self.stamp_s, stamp_s)

    def imu_sample(self, sample: ImuSample, gyro_bias_radps: np.ndarray) -> None:
        """Rotate by the gyro and move by the wheel speed over the sample's interval."""
        if sample.stamp_s <= self.stamp_s and np.isfinite(self.stamp_s):
            return
        self.imu.append(sample)
        if np.isfinite(self.stamp_s):
            dt = min(sample.stamp_s - self.stamp_s, 0.1)
            rate = np.asarray(sample.angular_velocity_radps) - gyro_bias_radps
            rotation = quat_to_matrix(self.quat_wxyz)
            self.position_m = self.position_m + rotation @ np.array([self.speed_mps * dt, 0, 0])
            self.quat_wxyz = quat_multiply(self.quat_wxyz, quat_from_rotvec(rate * dt))
            self.quat_wxyz /= np.linalg.norm(self.quat_wxyz)
        self.stamp_s = sample.stamp_s
        self.history.append((self.stamp_s, self.position_m.copy(), self.quat_wxyz.copy()))

    def pose_at(self, stamp_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The carried pose at ``stamp_s`` (the latest at or before it; now if none)."""
        for stamp, position, quat in reversed(self.history):
            if stamp <= stamp_s + 1e-9:
                return position, quat
        return self.position_m, self.quat_wxyz

    def correct(self, stamp_s: float, rotation: np.ndarray, translation_m: np.ndarray) -> None:
        """Put the pose at ``stamp_s`` to (rotation, translation), keeping the motion since.

        A match gives the pose at the end of its sweep; the pose now moves by the same
        correction, so the odometry carried from the sweep's end to now is kept.
        """
        then_p, then_q = self.pose_at(stamp_s)
        then_r = quat_to_matrix(then_q)
        now_r = quat_to_matrix(self.quat_wxyz)
        self.position_m = translation_m + rotation @ (then_r.T @ (self.position_m - then_p))
        self.quat_wxyz = matrix_to_quat(rotation @ then_r.T @ now_r)
        self.history.clear()

    def wheels(self, message: WheelOdometry) -> None:
        """The mean wheel speed since the previous encoder message."""
        previous = self._last_wheels
        if previous is not None and message.stamp_s <= previous.stamp_s:
            return
        self._last_wheels = message
        if previous is not None:
            metres = 2.0 * np.pi * message.wheel_radius_m / message.ticks_per_revolution
            travel = (np.asarray(message.ticks) - np.asarray(previous.ticks)) * metres
            self.speed_mps = float(np.mean(travel)) / (message.stamp_s - previous.stamp_s)


class RtkAnchoredScans:
    """What the NDT localizer and the NDT mapper share.

    An embedded GNSS/INS filter anchors them to the survey frame, odometry carries the pose
    between sweeps, and sweeps go to ``_scan``. Subclasses set ``self.ekf``,
    ``self.odometry`` and ``self.initialised``.
    """

    ekf: GnssInsEkf
    odometry: ScanOdometry
    initialised: bool

    def update(self, message: Any) -> None:
        """Feed the GNSS/INS filter; propagate; handle LiDAR sweeps; start from RTK."""
        self.ekf.update(message)
        if isinstance(message, ImuSample):
            self.odometry.imu_sample(message, self.ekf.bg if self.ekf.aligned else np.zeros(3))
        elif isinstance(message, WheelOdometry):
            self.odometry.wheels(message)
        elif isinstance(message, LidarScan):
            self._scan(message)
        if not self.initialised:
            self._try_initialise()

    def _rtk_start(self) -> bool:
        """Put the odometry on the filter's estimate if it is RTK-fixed; True if it was."""
        estimate = self.ekf.estimate()
        if estimate is None or estimate.mode != "rtk":
            return False
        self.odometry.set(estimate.position_m, estimate.quat_wxyz, estimate.stamp_s)
        self.initialised = True
        return True

    def _try_initialise(self) -> None:
        self._rtk_start()

    def _body_points(self, scan: LidarScan, max_range_m: float) -> np.ndarray:
        """The sweep deskewed to its end in base_link, within ``max_range_m`` horizontally."""
        bias = self.ekf.bg if self.ekf.aligned else None
        body = deskew(scan, list(self.odometry.imu), self.odometry.speed_mps, bias)
        return body[np.linalg.norm(body[:, :2], axis=1) < max_range_m]

    def _scan(self, scan: LidarScan) -> None:
        raise NotImplementedError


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
