"""LiDAR odometry fused with inertial navigation: the ICP study's filter, and KISS-ICP in it.

The filter of :class:`~nav_stack.localization.gnss_ins_ekf.GnssInsEkf` (strapdown INS with
its error-state covariance, aligned at a standstill on an RTK fix) takes, instead of wheel
speeds, the motion a scan registration measures between consecutive sweeps, and RTK-fixed
fixes when there are any:

- **Between scans** the registration gives the body's displacement ``d`` (in the body frame
  at the earlier scan) and its turn about z over ``dt``. The filter predicted the
  displacement ``p_k - p_{k-1}``; their difference over ``dt`` measures the error of the
  velocity the INS integrated, and the turn against the gyro's integrated turn measures the
  gyro's z bias. Both are gated (chi-square): a registration that disagrees with the INS by
  far more than either could drift is a failed registration and is not taken.
- **GNSS**: fixed solutions only (the study's "GNSS when RTK is fixed").
- **Modes**: ``rtk`` (a fix accepted within ``gnss_timeout_s``), ``lidar`` (registrations
  accepted), ``dead_reckoning`` (neither lately, sigma still small), ``lost`` (not aligned;
  or ``max_failed_registrations`` in a row without RTK; or the sigma past ``lost_sigma_m``):
  the localizer says so rather than drift silently.

:class:`KissIcpIns` registers with KISS-ICP (Vizzo et al., RA-L 2023; the ``kiss-icp``
package): its adaptive-threshold point-to-point ICP against a local voxel map, deskewing
each sweep with the per-point firing times, and seeded with the INS's own predicted motion
instead of KISS-ICP's constant-velocity guess. KISS-ICP estimates all six degrees of
freedom, but a 16-line scan constrains pitch and height poorly; the filter takes only the
horizontal displacement and the turn about z from it, and the IMU keeps roll and pitch.

:class:`SiftIcpIns` registers each levelled sweep onto the one before by ICP from the INS's
guess, and by the study's coarse-to-fine SIFT-ICP when that fails.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from kiss_icp.config import load_config
from kiss_icp.kiss_icp import KissICP
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from nav_stack.geometry import quat_to_matrix, skew, yaw_of
from nav_stack.localization.deskew import scan_in_body
from nav_stack.localization.gnss_ins_ekf import (
    _BG,
    _TH,
    _V,
    GATE_CHI2_1DOF,
    GATE_CHI2_2DOF,
    GnssInsEkf,
)
from nav_stack.localization.ndt import voxel_first_points
from nav_stack.messages import FixQuality, GnssFix, LidarScan, NavContext, WheelOdometry
from nav_stack.params import require_positive
from nav_stack.registration.icp import Registration, icp
from nav_stack.registration.sift_icp import sift_icp


def relative_motion(
    p_from: np.ndarray, R_from: np.ndarray, p_to: np.ndarray, R_to: np.ndarray
) -> np.ndarray:
    """The motion (4, 4) from one body pose to another, in the body frame of the first."""
    motion = np.eye(4)
    motion[:3, :3] = R_from.T @ R_to
    motion[:3, 3] = R_from.T @ (p_to - p_from)
    return motion


class LidarInsEkf(GnssInsEkf):
    """INS + LiDAR-odometry + RTK filter (module docstring); subclasses register the scans.

    Args:
        context: Mounts and site.
        displacement_sd_m: SD of a registration's horizontal displacement between sweeps.
        turn_sd_rad: SD of its turn about z.
        max_failed_registrations: Consecutive refused registrations (without RTK) after which
            the localizer says ``lost``.
        max_scan_gap_s: A sweep this long after the previous usable one (a blackout, a
            frozen driver, sweeps with too few points) is not registered across the gap: the
            registration starts again from it (None: registered across any gap).
        **ekf: The inertial filter's parameters (:class:`GnssInsEkf`).
    """

    name = "lidar_ins"

    def __init__(
        self,
        context: NavContext,
        displacement_sd_m: float = 0.02,
        turn_sd_rad: float = np.radians(0.1),
        max_failed_registrations: int = 5,
        max_scan_gap_s: float | None = None,
        **ekf: Any,
    ) -> None:
        require_positive(displacement_sd_m=displacement_sd_m, turn_sd_rad=turn_sd_rad)
        if max_scan_gap_s is not None:
            require_positive(max_scan_gap_s=max_scan_gap_s)
        self.max_scan_gap_s = max_scan_gap_s
        self.displacement_sd_m = displacement_sd_m
        self.turn_sd_rad = turn_sd_rad
        self.max_failed_registrations = max_failed_registrations
        super().__init__(context, **ekf)

    def reset(self) -> None:
        """Unaligned; no scan registered."""
        super().reset()
        self._previous_scan: tuple[float, np.ndarray, float, np.ndarray] | None = None
        self._last_registration_s = -np.inf
        self.registrations = 0
        self.failed_registrations = 0
        self._failures_in_a_row = 0
        self._reset_registration()

    def _reset_registration(self) -> None:
        """Forget the registration's state (a subclass's odometry)."""

    def _route(self, message: Any) -> None:
        """IMU, GNSS, LiDAR; wheel odometry only for the alignment."""
        if isinstance(message, LidarScan):
            self._on_scan(message)
        else:
            super()._route(message)

    @property
    def mode(self) -> str:
        """``rtk``, ``lidar``, ``dead_reckoning`` or ``lost`` (module docstring)."""
        if not self.aligned or self.imu_silent:
            return "lost"
        recent = self.stamp_s - self._last_fix_accepted_s <= self.gnss_timeout_s
        if recent and self._rejections == 0:
            return "rtk"
        if self._failures_in_a_row >= self.max_failed_registrations:
            return "lost"
        horizontal_sigma = float(np.sqrt(max(self.P[0, 0], self.P[1, 1])))
        if horizontal_sigma > self.lost_sigma_m:
            return "lost"
        if self.stamp_s - self._last_registration_s <= 0.5:
            return "lidar"
        return "dead_reckoning"

    def _on_wheels(self, message: WheelOdometry) -> None:
        if not self.aligned:
            super()._on_wheels(message)  # standstill detection for the alignment only

    def _on_gnss(self, fix: GnssFix) -> None:
        if self.aligned and fix.quality not in (FixQuality.RTK_FIXED, FixQuality.NONE):
            return  # RTK-fixed fixes only (NONE: the receiver says it has none)
        super()._on_gnss(fix)

    # ---------------------------------------------------------------------------------------

    def register(
        self, scan: LidarScan, predicted_motion: np.ndarray
    ) -> tuple[np.ndarray, float] | None:
        """The body's motion since the previous sweep, by registration, or None.

        Args:
            scan: The sweep.
            predicted_motion: (4, 4) the INS's predicted motion of the body from the previous
                sweep's end to this one's, in the body frame at the previous end.

        Returns:
            The displacement (3,) in the body frame at the previous sweep's end and the turn
            about z, or None when the registration has nothing to say (its first sweep).
        """
        raise NotImplementedError

    def _on_scan(self, scan: LidarScan) -> None:
        if not self.aligned or len(scan.points_m) < 50:
            return
        end_s = scan.stamp_s + scan.sweep_duration_s
        if end_s > self.stamp_s + 0.05:
            return  # the IMU has not reached the sweep's end yet (a late IMU: skip)
        # A ground robot's body velocity has no lateral or vertical part (a constraint of the
        # vehicle, not a sensor: the wheels are not read).
        self._correct_body_velocity(None, 0.0)
        R = quat_to_matrix(self.q)
        previous = self._previous_scan
        gap = self.max_scan_gap_s
        if previous is not None and gap is not None and self.stamp_s - previous[0] > gap:
            self._reset_registration()  # nothing registered across a gap (max_scan_gap_s)
            previous = None
        predicted = np.eye(4)
        if previous is not None:
            _, p_prev, _, R_prev = previous
            predicted = relative_motion(p_prev, R_prev, self.p, R)
        motion = self.register(scan, predicted)
        if previous is not None and motion is not None:
            self._correct_motion(previous, motion)
        self._previous_scan = (self.stamp_s, self.p.copy(), yaw_of(self.q), quat_to_matrix(self.q))

    def _correct_motion(
        self,
        previous: tuple[float, np.ndarray, float, np.ndarray],
        motion: tuple[np.ndarray, float],
    ) -> None:
        t_prev, p_prev, yaw_prev, R_prev = previous
        dt = self.stamp_s - t_prev
        if dt <= 1e-3:
            return
        displacement_body, turn = motion
        measured = R_prev @ displacement_body  # world frame
        predicted = self.p - p_prev
        # (measured - predicted) / dt = dv + R [d]x dtheta / dt: the mean error of the
        # velocity the INS integrated, and its attitude error turning the measured motion.
        residual = (measured - predicted)[:2] / dt
        H = np.zeros((2, 15))
        H[:, _V] = np.eye(3)[:2]
        H[:, _TH] = (quat_to_matrix(self.q) @ skew(displacement_body))[:2] / dt
        noise = np.eye(2) * (self.displacement_sd_m / dt) ** 2
        accepted = self._correct(H, residual, noise, GATE_CHI2_2DOF)
        # The turn: the gyro integrated (omega - b_g) over dt; its z bias error turns it.
        predicted_turn = float(np.angle(np.exp(1j * (yaw_of(self.q) - yaw_prev))))
        turn_residual = float(np.angle(np.exp(1j * (turn - predicted_turn))))
        H_turn = np.zeros((1, 15))
        H_turn[0, _BG.start + 2] = -dt
        turn_noise = np.array([[self.turn_sd_rad**2]])
        if accepted:
            accepted = self._correct(H_turn, np.array([turn_residual]), turn_noise, GATE_CHI2_1DOF)
        if accepted:
            self.registrations += 1
            self._failures_in_a_row = 0
            self._last_registration_s = self.stamp_s
        else:
            self._refuse_registration()

    def _refuse_registration(self) -> None:
        """Count a registration that failed or was refused (``lost`` after too many)."""
        self.failed_registrations += 1
        self._failures_in_a_row += 1


KISS_CONVERGENCE = 1e-4
"""KISS-ICP's convergence criterion: registration stops at the first iteration whose update
(the norm of its 6-vector, metres and radians) is below it. This is KISS-ICP's own default,
kept after measuring coarser ones. ``benchmarks/bench_kiss.py`` (the tag study's drive, 1,415
sweeps registered again from the INS's guesses, one core, machine otherwise idle), 1e-4 / 1e-3
/ 2e-3 / 5e-3 / 1e-2: 61.1 / 29.7 / 18.4 / 10.8 / 9.5 ms a sweep, with the same accuracy to
5e-3 (the motion's error over 5 s 3.0 / 2.8 / 2.6 / 2.9 / 3.2 cm and 0.184 / 0.175 / 0.173 /
0.168 / 0.169 degrees RMS; 0.51-0.52 m at the end of the drive). But a step under the
criterion does not bound the distance to the optimum when the guess is poor: at 5e-3 the
gates failed after a 3 s LiDAR blackout (``faults_lio_sam``: misleading 2.1 s, 7.0 m silent
error, both gated at 0) and after an IMU bias step (``faults_kiss_icp_ins``: misleading
0.12 s, gate 0.1 s). The LIO-SAM family has used 5e-3 since it stopped taking the motion of
the sweep after a gap (``lio_sam.LIO_SAM_KISS_CONVERGENCE``). The INS filters keep 1e-4: a
coarse registration stops short of the optimum on the side of its guess, the INS's, and a
filter whose only correction is that motion cannot then see its own bias. Measured,
``faults_kiss_icp_ins`` seed 0 (2026-12-25): 13.0 cm RMS at 1e-4; at 5e-3 with the tight
criterion resumed whenever the coarse result moved more than 5 cm or 0.6 degrees from the
guess (4 of 376 sweeps), 18.7 cm, and the bias step misleading for 0.7 s."""


KISS_INS_MAX_POINTS_PER_VOXEL = 10
"""Points KISS-ICP keeps in a voxel of ``kiss_icp_ins``'s local map: 10, half KISS-ICP's
default. The cost of a registration is its iterations' nearest-neighbour searches over the
27 voxels around each point, and the map's voxels fill to the cap where the canopy returns
leaves. Measured (``scenarios/papers/sift_icp_ins/kiss_voxel.yaml``, the ICP study's closed
canopy, field realism, seeds 0-9, 20 and 10 paired, 2026-12-25 on an AVX2 host; the table is
``tables/kiss_voxel.csv``): ATE 11.8 and 12.0 cm mean (10 minus 20 +0.2 cm, standard error
1.4), horizontal error at the end 7.4 and 5.9 cm (-1.5 +- 3.5), stated-covariance NEES 2.1
and 1.7 (-0.43 +- 0.35), misleading 6.2 % and 4.9 % of seeds 0 and 8 at 20, at most 0.1 %
at 10, real time 0.90x and 1.23x (two runs at once). The same accuracy for a third less
time; an earlier measure on three seeds (12.1 / 10.5 / 10.4 cm against 11.1 / 8.7 / 10.3)
was inside this spread. The LIO-SAM family keeps KISS-ICP's 20."""


DESKEW_GAP_SWEEPS = 1.5
"""A sweep ending more than this many sweep durations after the previous one's end follows a
gap (:class:`KissOdometry`'s deskew)."""


def scaled_motion(motion: np.ndarray, fraction: float) -> np.ndarray:
    """``fraction`` of a (4, 4) motion.

    Its turn (as a rotation vector) and its translation scaled alike: a constant velocity and
    turn rate over the motion's span.
    """
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(
        fraction * Rotation.from_matrix(motion[:3, :3]).as_rotvec()
    ).as_matrix()
    out[:3, 3] = fraction * motion[:3, 3]
    return out


class KissOdometry:
    """KISS-ICP as a LiDAR odometry of base_link, seeded with a predicted motion.

    KISS-ICP (Vizzo et al., RA-L 2023; the ``kiss-icp`` package) registers each sweep,
    deskewed with its per-point firing times, onto a local voxel map with an adaptive
    threshold. Here its constant-velocity guess is replaced by the caller's predicted motion
    (an INS's), and it runs on one thread: its parallel reductions sum in a varying order,
    and the same sweeps must give the same estimate.

    KISS-ICP deskews a sweep with the motion since the previous one, taking it to span the
    sweep. After a gap (a blackout, dropped or empty sweeps: more than
    :data:`DESKEW_GAP_SWEEPS` sweep durations since the previous sweep's end) that motion
    spans the gap, so the sweep is deskewed here with the predicted motion's share of its
    own duration instead: deskewed with the whole of it, the first sweep after a 3 s
    blackout was smeared over the 2.1 m driven meanwhile, went into the local map so, and
    the next sweep registered 16 cm off (``april_lio_sam_gnss``, gates' faults, seed 1).

    Args:
        voxel_m: The local map's voxel (KISS-ICP's rule: range / 100; 1 m for 100 m).
        max_range_m: Points farther than this are not used.
        min_range_m: Points nearer than this (the robot itself) are not used.
        convergence: KISS-ICP's convergence criterion (:data:`KISS_CONVERGENCE`).
        max_points_per_voxel: Points KISS-ICP keeps in a voxel of its local map (None:
            KISS-ICP's default).
    """

    def __init__(
        self,
        voxel_m: float,
        max_range_m: float,
        min_range_m: float,
        convergence: float = KISS_CONVERGENCE,
        max_points_per_voxel: int | None = None,
    ) -> None:
        config = load_config(None)
        config.data.max_range = max_range_m
        config.data.min_range = min_range_m
        config.data.deskew = True
        config.mapping.voxel_size = voxel_m
        if max_points_per_voxel is not None:
            config.mapping.max_points_per_voxel = max_points_per_voxel
        config.registration.max_num_threads = 1
        config.registration.convergence_criterion = convergence
        self._kiss = KissICP(config)
        self.pose: np.ndarray | None = None
        """(4, 4) base_link at the last sweep's end in KISS-ICP's frame (None before one)."""
        self.frame_m = np.zeros((0, 3))
        """(N, 3) the last sweep deskewed to its end and cropped to the ranges, in base_link."""
        self._previous_end_s = -np.inf

    def register(self, scan: LidarScan, predicted_motion: np.ndarray) -> np.ndarray | None:
        """The motion (4, 4) of base_link from the previous sweep's end to this one's.

        Args:
            scan: The sweep.
            predicted_motion: (4, 4) the predicted motion over the same span, in the body
                frame at the previous sweep's end.

        Returns:
            The registered motion in the same frame, or None for the first sweep.
        """
        rotation = quat_to_matrix(scan.extrinsics.quat_wxyz)
        body = scan.points_m @ rotation.T + np.asarray(scan.extrinsics.translation_m)
        times = np.asarray(scan.time_offset_s, dtype=float)
        # All-equal stamps with deskew on abort KISS-ICP (NOTES.md): then no deskew.
        stamps = times if np.ptp(times) > 0.0 else np.zeros(0)
        end_s = scan.stamp_s + scan.sweep_duration_s
        span_s, self._previous_end_s = end_s - self._previous_end_s, end_s
        points = body.astype(np.float64)
        if self.pose is not None:
            if len(stamps) and span_s > DESKEW_GAP_SWEEPS * scan.sweep_duration_s:
                # Deskewed here with the sweep's share of the motion; KISS-ICP then neither
                # deskews again nor changes the cropped points (class docstring).
                over_sweep = scaled_motion(predicted_motion, scan.sweep_duration_s / span_s)
                points = self._kiss.preprocessor.preprocess(points, stamps, over_sweep)
                stamps = np.zeros(0)
            self._kiss.last_delta = predicted_motion  # the INS's guess, not constant velocity
        self.frame_m, _ = self._kiss.register_frame(points, stamps)
        pose = np.array(self._kiss.last_pose, dtype=float)
        previous, self.pose = self.pose, pose
        if previous is None:
            return None
        return np.asarray(np.linalg.inv(previous) @ pose)


class KissIcpIns(LidarInsEkf):
    """:class:`LidarInsEkf` with KISS-ICP as the LiDAR odometry (module docstring).

    Args:
        context: Mounts and site.
        voxel_m: KISS-ICP's local-map voxel (its rule: range / 100; 1 m for the C16's 100 m).
        max_range_m: Points farther than this are not used.
        min_range_m: Points nearer than this (the robot itself) are not used.
        max_points_per_voxel: Points KISS-ICP keeps in a voxel of its local map
            (:data:`KISS_INS_MAX_POINTS_PER_VOXEL`).
        max_scan_gap_s: As :class:`LidarInsEkf`'s, 0.5 s here: KISS-ICP registers onto its
            local map from the INS's guess, and across a 3 s blackout in a periodic row it
            locked onto the next trees (1.7 m off, stating decimetres; gates' dense canopy,
            seed 1). :class:`SiftIcpIns` starts again after a gap too.
        **params: :class:`LidarInsEkf`'s parameters.
    """

    name = "kiss_icp_ins"

    def __init__(
        self,
        context: NavContext,
        voxel_m: float = 0.5,
        max_range_m: float = 50.0,
        min_range_m: float = 1.0,
        max_points_per_voxel: int = KISS_INS_MAX_POINTS_PER_VOXEL,
        max_scan_gap_s: float | None = 0.5,
        **params: Any,
    ) -> None:
        require_positive(
            voxel_m=voxel_m, max_range_m=max_range_m, max_points_per_voxel=max_points_per_voxel
        )
        self.voxel_m = voxel_m
        self.max_range_m = max_range_m
        self.min_range_m = min_range_m
        self.max_points_per_voxel = max_points_per_voxel
        super().__init__(context, max_scan_gap_s=max_scan_gap_s, **params)

    def _reset_registration(self) -> None:
        self.odometry = KissOdometry(
            self.voxel_m,
            self.max_range_m,
            self.min_range_m,
            max_points_per_voxel=self.max_points_per_voxel,
        )

    def register(
        self, scan: LidarScan, predicted_motion: np.ndarray
    ) -> tuple[np.ndarray, float] | None:
        """KISS-ICP's motion of the body between this sweep's end and the previous one's."""
        delta = self.odometry.register(scan, predicted_motion)
        if delta is None:
            return None
        turn = float(np.arctan2(delta[1, 0], delta[0, 0]))
        return delta[:3, 3], turn


class SiftIcpIns(LidarInsEkf):
    """:class:`LidarInsEkf` with the ICP study's registration between sweeps.

    Each sweep is taken into base_link, deskewed with the INS's predicted motion over it
    (the turn and the displacement spread linearly over the firing times), levelled by the
    INS's roll and pitch (the study levels every scan by the IMU's attitude), stripped of the
    ground (points less than ``ground_clearance_m`` above the lowest 5 % of the sweep) and
    thinned to one measured point per ``voxel_m`` voxel (:func:`voxel_first_points`; voxel
    centroids doubled the registrations' error). It is registered onto the sweep before it
    in 4 DOF (turn about z, translation):

    - by ICP from the INS's predicted motion; accepted when it converged with at least
      ``min_inlier_fraction`` of the points paired within 0.5 m;
    - otherwise by the whole coarse-to-fine SIFT-ICP
      (:func:`nav_stack.registration.sift_icp.sift_icp`: keypoints, FPFH, SAC-IA, ICP),
      which does not need the guess, under the same acceptance test;
    - otherwise the registration failed (counted towards ``lost``).

    The study runs SIFT-ICP on every scan; here the coarse stage runs only when the INS's
    guess does not lead ICP home, because it costs about ten times a guided ICP (features
    of both sweeps and a thousand SAC-IA samples; see ``benchmarks/bench_registration.py``)
    while 0.1 s after the last sweep the INS is within centimetres of the answer.

    Args:
        context: Mounts and site.
        voxel_m: The clouds' thinning voxel.
        max_range_m: Points farther than this are not used.
        ground_clearance_m: Height above the ground below which points are dropped.
        min_inlier_fraction: Acceptance test of a registration (see above).
        seed: Seed of SAC-IA's samples (the same sweeps give the same estimate).
        max_scan_gap_s: As :class:`LidarInsEkf`'s, 0.5 s here (as KISS-ICP's). A
            registration across a gap is a velocity measured over the gap, to
            ``displacement_sd_m`` over its duration: after a 2 s frozen driver (gates' dense
            canopy, seed 0) ICP from the INS's guess converged next to it (0.17 m off where
            the guess was 0.16 m off), the coarse stage 0.26 m off, and either one, taken as
            the velocity to 1 cm/s, left a 0.15 m/s error that the sweeps after could not
            correct (1.4 m off, misleading 2.9 s).
        **params: :class:`LidarInsEkf`'s parameters.
    """

    name = "sift_icp_ins"

    def __init__(
        self,
        context: NavContext,
        voxel_m: float = 0.2,
        max_range_m: float = 40.0,
        ground_clearance_m: float = 0.3,
        min_inlier_fraction: float = 0.6,
        seed: int = 0,
        max_scan_gap_s: float | None = 0.5,
        **params: Any,
    ) -> None:
        require_positive(voxel_m=voxel_m, max_range_m=max_range_m)
        self.voxel_m = voxel_m
        self.max_range_m = max_range_m
        self.ground_clearance_m = ground_clearance_m
        self.min_inlier_fraction = min_inlier_fraction
        self.seed = seed
        super().__init__(context, max_scan_gap_s=max_scan_gap_s, **params)

    def _reset_registration(self) -> None:
        self._previous_cloud: np.ndarray | None = None
        self._previous_level = np.eye(3)
        self._rng = np.random.default_rng(self.seed)
        self.coarse_registrations = 0
        """Sweeps the coarse stage (SAC-IA) was needed for."""

    def _cloud(
        self, scan: LidarScan, predicted_motion: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The sweep deskewed, levelled, without ground, thinned; and the levelling rotation."""
        points = scan_in_body(scan)
        # Deskew: a point fired dt before the sweep's end was taken by the body as it stood
        # dt / T of the predicted motion earlier.
        fraction = (np.asarray(scan.time_offset_s) - scan.sweep_duration_s) / max(
            scan.sweep_duration_s, 1e-6
        )
        turn = np.arctan2(predicted_motion[1, 0], predicted_motion[0, 0]) * fraction
        step = predicted_motion[:3, :3].T @ predicted_motion[:3, 3]  # in the end's frame
        cos, sin = np.cos(turn), np.sin(turn)
        x, y = points[:, 0], points[:, 1]
        points = np.column_stack([cos * x - sin * y, sin * x + cos * y, points[:, 2]])
        points += fraction[:, None] * step
        # Level: R = Rz(yaw) R_level, so R_level = Rz(-yaw) R.
        attitude = quat_to_matrix(self.q)
        yaw = yaw_of(self.q)
        level = (
            np.array(
                [[np.cos(yaw), np.sin(yaw), 0.0], [-np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
            )
            @ attitude
        )
        points = points @ level.T
        near = np.linalg.norm(points[:, :2], axis=1) <= self.max_range_m
        points = points[near]
        if len(points) == 0:
            return points, level
        ground_z = np.percentile(points[:, 2], 5.0)
        points = points[points[:, 2] > ground_z + self.ground_clearance_m]
        return voxel_first_points(points, self.voxel_m), level

    def register(
        self, scan: LidarScan, predicted_motion: np.ndarray
    ) -> tuple[np.ndarray, float] | None:
        """The body's motion since the previous sweep by guided ICP, else SIFT-ICP."""
        cloud, level = self._cloud(scan, predicted_motion)
        previous, self._previous_cloud = self._previous_cloud, cloud
        previous_level, self._previous_level = self._previous_level, level
        if previous is None or len(cloud) < 50 or len(previous) < 50:
            return None
        # The predicted motion between the levelled frames: about z, and the translation.
        guess_rotation = previous_level @ predicted_motion[:3, :3] @ level.T
        yaw = np.arctan2(guess_rotation[1, 0], guess_rotation[0, 0])
        guess = np.eye(3)
        guess[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        guess_t = previous_level @ predicted_motion[:3, 3]
        tree = cKDTree(previous)
        found = icp(
            cloud,
            previous,
            guess,
            guess_t,
            max_iterations=30,
            max_correspondence_m=0.5,
            target_tree=tree,
            levelled=True,
        )
        if not self._acceptable(found):
            self.coarse_registrations += 1
            found, _ = sift_icp(cloud, previous, self._rng, target_tree=tree, levelled=True)
            if not self._acceptable(found):
                self._refuse_registration()
                return None
        # Body motion: translation in the previous levelled frame, into its body frame.
        displacement = previous_level.T @ found.translation_m
        turn = float(np.arctan2(found.rotation[1, 0], found.rotation[0, 0]))
        return displacement, turn

    def _acceptable(self, found: Registration) -> bool:
        return found.converged and found.inlier_fraction >= self.min_inlier_fraction
