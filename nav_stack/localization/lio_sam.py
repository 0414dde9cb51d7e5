"""LIO-SAM on gtsam: a factor graph of IMU pre-integration, LiDAR odometry and RTK fixes.

The tag study's estimator (Shan et al., "LIO-SAM", IROS 2020) without its tags: keyframes
of base_link in the map frame (world ENU), each a pose, a velocity and an IMU bias, smoothed
incrementally by iSAM2 (Kaess et al. 2012).

- **Alignment** as :class:`~nav_stack.localization.gnss_ins_ekf.GnssInsEkf` aligns (at a
  standstill on an RTK fix, or from the GNSS track in motion); its state and covariance are
  the first keyframe's priors. The fix gives the start in the map frame; ``lio_sam`` takes
  no fix after it (the drift baseline), ``lio_sam_gnss`` takes RTK-fixed ones.
- **LiDAR odometry**: KISS-ICP (:class:`~nav_stack.localization.lidar_ins.KissOdometry`,
  seeded with the IMU's predicted motion) registers every sweep; a sweep whose registered
  motion disagrees with the IMU's prediction by more than ``registration_gate_m`` is a
  failed registration (its span is bridged by the IMU alone), and the IMU alone bridges a
  gap in the sweeps longer than ``max_scan_gap_s`` (the sweep after it is registered, its
  motion not used). A new keyframe is made when the registered motion since the last one
  passes ``keyframe_distance_m`` or ``keyframe_angle_rad`` (LIO-SAM's 1 m and 0.2 rad), or
  ``keyframe_interval_s`` has passed (a standing robot's IMU biases are held by the
  odometry's "no motion").
- **Factors per keyframe**: a ``CombinedImuFactor`` over the IMU samples since the last
  keyframe (Forster et al. 2017 pre-integration, bias random walk included) with the IMU's
  believed datasheet noise; a ``BetweenFactorPose3`` of the odometry's relative motion
  (Huber kernel; a 16-line scan constrains roll, pitch and height poorly, so those sigmas
  are loose and gravity, through the IMU factor, keeps them); for ``lio_sam_gnss`` a
  ``GPSFactorArm`` (antenna lever arm) for an RTK-fixed fix at most ``gnss_timeout_s`` old,
  brought forward by the velocity, with the receiver's reported sigma and a Huber kernel.
  RTK fixed fixes that keep disagreeing with the estimate (the robot was moved) make the
  next one Gaussian (``_check_against``); the IMU and odometry factors of the keyframe
  interval in which the robot was moved are then replaced by loose ones (``_cut_chain``),
  and iSAM2 iterates ``GNSS_JUMP_ITERATIONS`` times, as LIO-SAM does after a GPS factor.
- **Between keyframes** the estimate is the IMU propagated from the last optimised keyframe
  (the filter's strapdown mechanisation and covariance, reset to the graph's state and
  marginal covariances at each keyframe), as LIO-SAM's IMU odometry does, except that at
  every registered sweep its horizontal position becomes the keyframe's carried by the
  registered motion since it (the IMU alone, with the velocity a keyframe leaves it,
  drifts decimetres in a keyframe interval; the attitude, height and velocity stay the
  IMU's, which a 16-line scan holds worse).

- **Loop closures** (LIO-SAM's, on distance travelled rather than time, so that a slow
  robot does not close loops with the stretch it has just driven): at most every
  ``loop_interval_s``, a new keyframe within ``loop_radius_m`` of one made more than
  ``loop_min_travel_m`` of travel ago and facing within ``loop_max_turn_rad`` of it (a
  headland or a row driven again the same way; a row seen from the next alley is not the
  same surface: a LiDAR sees the near half of each trunk and of each leaf cluster, and
  matches across the row were measured 12 cm off, median, against 5 cm sigma) is registered by
  levelled point-to-point ICP (:func:`~nav_stack.registration.icp.icp`) onto the clouds of
  that keyframe and its ``loop_submap_keyframes`` neighbours either side, at their optimised
  poses, from the graph's own estimate; a converged match with an RMS residual within
  ``loop_max_residual_m`` and at least ``loop_min_inlier_fraction`` of the points paired
  becomes a ``BetweenFactorPose3`` between the two keyframes (Huber kernel).
- **The map**: every keyframe keeps its sweep (deskewed by KISS-ICP, thinned to
  ``map_voxel_m``); :meth:`LioSam.keyframe_map` lays them at the optimised keyframe poses
  (the pose-graph map ``orchard-sim map --method`` offers).
- **Doubt** (what the marginals cannot know): the stated covariance adds the base filter's
  consider terms (counted from the last GNSS factor or, with tags, the last tag factor's
  keyframe), the move a refused registration saw (a sweep more than
  ``registration_gate_m`` from the IMU's prediction: a robot moved between two sweeps), and
  the newest odometry factor's residual when the optimised graph leaves it outside its
  noise. If iSAM2 cannot solve, the graph starts again from the filter's state
  (``_update``) rather than ending the run.

Modes: ``rtk`` (a GNSS factor within the last ``gnss_timeout_s`` of keyframes, and no fix
since that says RTK is gone), ``lidar``
(registrations accepted within 0.5 s), ``dead_reckoning`` (neither), ``lost`` (not aligned;
``max_failed_registrations`` in a row without RTK; or the horizontal sigma past
``lost_sigma_m``).

``april_lio_sam`` and ``april_lio_sam_gnss`` (:class:`AprilLioSam`) add the tag study's
AprilTag factors: one reprojection factor per sighting on its four corners, the surveyed
tags and the camera mount as variables (:mod:`~nav_stack.localization.tag_factors`), and
mode ``tag``. The detector runs on a thread of its own, as on a robot, while the LiDAR and
the IMU are processed; a frame's detections are taken, in the order the frames came, when
the next keyframe is added (the only place they are used), so the graph is the same as if
each frame had been detected when it arrived.
"""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import cv2
import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from nav_stack.geometry import geodetic_to_enu, matrix_to_quat, quat_to_matrix, wrap_angle
from nav_stack.localization.gnss_ins_ekf import (
    _BA,
    _BG,
    _P,
    _TH,
    _V,
    GATE_CHI2_2DOF,
    GnssInsEkf,
)
from nav_stack.localization.lidar_ins import KissOdometry, relative_motion
from nav_stack.localization.ndt import voxel_downsample
from nav_stack.localization.tag_factors import sighting_factor, sighting_noise
from nav_stack.messages import (
    CameraFrame,
    FixQuality,
    GnssFix,
    ImuSample,
    LidarScan,
    NavContext,
    WheelOdometry,
)
from nav_stack.params import require_positive
from nav_stack.perception.apriltag import AprilTagDetector, TagDetection
from nav_stack.registration.icp import icp


def _pose3(position_m: np.ndarray, quat_wxyz: np.ndarray) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(quat_to_matrix(quat_wxyz)), np.asarray(position_m, float))


def _huber(sigmas: np.ndarray, k: float) -> gtsam.noiseModel.Base:
    base = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, dtype=float))
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), base)


GNSS_JUMP_ITERATIONS = 5
"""ISAM2 updates after a GNSS factor that moves the graph onto fixes it disagreed with, as
LIO-SAM's mapOptimization does after a GPS factor or a loop closure (five ``isam->update()``):
with one, after a 1 m kidnap the estimate reached the fixes over a second while its
marginals stated 2 cm at once (0.13 m off, misleading 0.5 s; 0.1 s with five)."""


CUT_KEYFRAMES_BACK = 100
"""How many keyframes back the graph can be cut where the robot was moved (``_cut_chain``):
a move is seen at the next RTK fixed fix, within seconds."""


LIO_SAM_KISS_CONVERGENCE = 5e-3
"""KISS-ICP's convergence criterion in the LIO-SAM family, coarser than the INS filters'
(:data:`~nav_stack.localization.lidar_ins.KISS_CONVERGENCE`, KISS-ICP's default, 1e-4):
registration is most of a keyframe's cost, and 5e-3 took a fifth of the time a sweep with
the same motion accuracy (the constant's measurements). The coarse criterion's failures
there, a poor guess after a gap, do not reach the graph: the sweep after a gap is registered
but its motion is not used (``max_scan_gap_s``). Measured, ``benchmarks/bench_graph.py`` (the
camera at 10 Hz), 1e-4 / 5e-3 alternated in one session, machine otherwise idle: RTF 1.05 /
1.43 / 0.92 / 1.43, 5.2 / 5.0 cm RMS."""


class LioSam(GnssInsEkf):
    """LIO-SAM without tags (module docstring): IMU + LiDAR odometry, GNSS if ``use_gnss``.

    Args:
        context: Mounts and site.
        keyframe_distance_m: Registered travel that makes a new keyframe.
        keyframe_angle_rad: Registered turn that makes one.
        keyframe_interval_s: Longest time between keyframes.
        odometry_translation_sd_m: Sigma of the odometry's horizontal translation per
            keyframe (height: four times it).
        odometry_yaw_sd_rad: Sigma of its turn about z per keyframe (roll, pitch: ten times).
        gnss_timeout_s: A fix this old or older makes no factor; GNSS factors within it
            make the mode ``rtk``.
        registration_gate_m: A sweep whose registered translation is this far from the
            IMU's prediction failed.
        max_scan_gap_s: A sweep this long after the previous one (a blackout, a frozen
            driver) is registered (KISS-ICP's local map goes on) but its motion is not
            used: the IMU alone bridges the gap, as for a refused sweep, and the odometry
            carries on from that sweep. Across a 3 s blackout a standing ``lio_sam`` whose
            IMU had drifted 2.9 m over it (its SD past 0.5 m) matched the next tree of the
            row from that guess, 2.9 m off and within the gate (gates' ``faults_lio_sam``,
            seed 0); from a perfect guess the first sweep after a 2 s gap registered 12 cm
            off onto the local map behind it (``tests/nav/test_registration.py``).
        max_failed_registrations: Consecutive failed sweeps (without RTK) after which the
            localizer says ``lost``.
        huber_k: The Huber kernels' threshold, in sigmas.
        voxel_m: KISS-ICP's local-map voxel.
        kiss_convergence: KISS-ICP's convergence criterion (:class:`KissOdometry`).
        max_range_m: Points farther than this are not used.
        min_range_m: Points nearer than this are not used.
        map_voxel_m: Each keyframe's sweep is kept thinned to one point per voxel this big.
        loop_radius_m: A keyframe this close (horizontally, as estimated) to an old one is a
            loop-closure candidate ...
        loop_min_travel_m: ... if the robot has travelled this far since the old one.
        loop_interval_s: Shortest time between loop-closure attempts.
        loop_max_turn_rad: ... and if it faces within this of the old one's heading (module
            docstring: a row seen from its other side is not the same surface).
        loop_submap_keyframes: The old keyframe's neighbours either side whose clouds are
            matched against.
        loop_max_iterations: The loop-closure ICP's iteration limit (LIO-SAM's 100: at 30,
            none of the 40 attempts of a ``lio_sam`` that had drifted 1.5 m along a row
            converged, still sliding back at 0.09-0.13 m residual; at 100 it closed 36).
        loop_max_residual_m: Largest RMS residual of an accepted loop-closure match (on two
            mapping drives the right closures left 0.088-0.108 m, and those 10-28 cm off
            0.167-0.199 m).
        loop_min_inlier_fraction: Smallest share of the sweep's points paired in it.
        loop_translation_sd_m: Sigma of a loop closure's horizontal translation (height:
            four times it).
        loop_yaw_sd_rad: Sigma of its turn about z (roll, pitch: ten times).
        gnss_disagreement_s: How long RTK fixed fixes must disagree with the estimate beyond
            its stated covariance before a GNSS factor without the Huber kernel moves the
            graph onto them (the robot was moved; see ``_check_against``).
        **ekf: The IMU's noise and the alignment (:class:`GnssInsEkf`).
    """

    name = "lio_sam"
    use_gnss = False

    def __init__(
        self,
        context: NavContext,
        keyframe_distance_m: float = 1.0,
        keyframe_angle_rad: float = 0.2,
        keyframe_interval_s: float = 1.0,
        odometry_translation_sd_m: float = 0.02,
        odometry_yaw_sd_rad: float = float(np.radians(0.2)),
        gnss_timeout_s: float = 1.5,
        registration_gate_m: float = 0.3,
        max_scan_gap_s: float = 0.5,
        max_failed_registrations: int = 5,
        huber_k: float = 1.345,
        voxel_m: float = 0.5,
        kiss_convergence: float = LIO_SAM_KISS_CONVERGENCE,
        max_range_m: float = 50.0,
        min_range_m: float = 1.0,
        map_voxel_m: float = 0.1,
        loop_radius_m: float = 8.0,
        loop_min_travel_m: float = 25.0,
        loop_interval_s: float = 1.0,
        loop_max_turn_rad: float = float(np.radians(30.0)),
        loop_submap_keyframes: int = 10,
        loop_max_iterations: int = 100,
        loop_max_residual_m: float = 0.15,
        loop_min_inlier_fraction: float = 0.6,
        loop_translation_sd_m: float = 0.05,
        loop_yaw_sd_rad: float = float(np.radians(0.3)),
        gnss_disagreement_s: float = 0.5,
        **ekf: Any,
    ) -> None:
        require_positive(
            gnss_disagreement_s=gnss_disagreement_s,
            map_voxel_m=map_voxel_m,
            loop_radius_m=loop_radius_m,
            loop_min_travel_m=loop_min_travel_m,
            loop_max_iterations=loop_max_iterations,
            loop_max_residual_m=loop_max_residual_m,
            loop_min_inlier_fraction=loop_min_inlier_fraction,
            loop_translation_sd_m=loop_translation_sd_m,
            loop_yaw_sd_rad=loop_yaw_sd_rad,
            keyframe_distance_m=keyframe_distance_m,
            keyframe_angle_rad=keyframe_angle_rad,
            keyframe_interval_s=keyframe_interval_s,
            odometry_translation_sd_m=odometry_translation_sd_m,
            odometry_yaw_sd_rad=odometry_yaw_sd_rad,
            registration_gate_m=registration_gate_m,
            max_scan_gap_s=max_scan_gap_s,
            huber_k=huber_k,
            voxel_m=voxel_m,
            kiss_convergence=kiss_convergence,
            max_range_m=max_range_m,
        )
        self.keyframe_distance_m = keyframe_distance_m
        self.keyframe_angle_rad = keyframe_angle_rad
        self.keyframe_interval_s = keyframe_interval_s
        self.odometry_translation_sd_m = odometry_translation_sd_m
        self.odometry_yaw_sd_rad = odometry_yaw_sd_rad
        self.registration_gate_m = registration_gate_m
        self.max_scan_gap_s = max_scan_gap_s
        self.max_failed_registrations = max_failed_registrations
        self.huber_k = huber_k
        self.voxel_m = voxel_m
        self.kiss_convergence = kiss_convergence
        self.max_range_m = max_range_m
        self.min_range_m = min_range_m
        self.map_voxel_m = map_voxel_m
        self.loop_radius_m = loop_radius_m
        self.loop_min_travel_m = loop_min_travel_m
        self.loop_interval_s = loop_interval_s
        self.loop_max_turn_rad = loop_max_turn_rad
        self.loop_submap_keyframes = loop_submap_keyframes
        self.loop_max_iterations = loop_max_iterations
        self.loop_max_residual_m = loop_max_residual_m
        self.loop_min_inlier_fraction = loop_min_inlier_fraction
        self.loop_translation_sd_m = loop_translation_sd_m
        self.loop_yaw_sd_rad = loop_yaw_sd_rad
        self.gnss_disagreement_s = gnss_disagreement_s
        super().__init__(context, gnss_timeout_s=gnss_timeout_s, **ekf)

    def reset(self) -> None:
        """Unaligned, no graph."""
        super().reset()
        self.isam = _new_isam()
        self.keyframes = 0
        self._graph_ready = False
        self._keyframe_s = -np.inf
        self._odometry = KissOdometry(
            self.voxel_m, self.max_range_m, self.min_range_m, self.kiss_convergence
        )
        self._since_keyframe = np.eye(4)
        self._since_keyframe_valid = True
        self._previous_sweep: tuple[np.ndarray, np.ndarray] | None = None
        self._keyframe_pose: tuple[np.ndarray, np.ndarray] = (self.p.copy(), np.eye(3))
        self._pim: gtsam.PreintegratedCombinedMeasurements | None = None
        self._fix: tuple[float, np.ndarray, np.ndarray] | None = None  # stamp, ENU, reported SD
        self._fix_robust = True  # the next GNSS factor under the Huber kernel
        self._disagree_since_s: float | None = None
        self._agreed_s = -np.inf  # the last RTK fixed fix the estimate explained
        self._chain_factors: dict[int, list[int]] = {}  # keyframe j: iSAM2 indices, j-1 to j
        self.chain_cuts = 0
        """Times the graph was cut where the robot was moved (``_cut_chain``)."""
        self._cut_after_s: float | None = None  # cut at the next keyframe (a subclass's)
        self._residual_var_m2 = 0.0  # the newest keyframe's (_odometry_residual_var_m2)
        self._first_keyframe = 0  # the graph's first keyframe (later after a restart)
        self._frozen_poses = np.zeros((0, 12))  # keyframes before it, as last optimised
        self.graph_restarts = 0
        """Times iSAM2 could not solve and the graph was started again (``_update``)."""
        # The last 10 sweeps the registration refused: each one's stamp -> the sweep's before it.
        self._failed_registrations_s: dict[float, float] = {}
        self._last_sweep_s = -np.inf  # the filter's time at the latest sweep registered
        self._last_gnss_factor_s = -np.inf
        self._rtk_now = True  # the latest fix was RTK fixed (or none was refused yet)
        self._last_registration_s = -np.inf
        self._failures_in_a_row = 0
        self.registrations = 0
        self.failed_registrations = 0
        self.gnss_factors = 0
        self.marginal_failures = 0
        self.keyframe_clouds: list[np.ndarray] = []
        """Each keyframe's sweep (float32, base_link at the keyframe), by keyframe index."""
        self.timings_s: dict[str, list[float]] = {"keyframe": [], "loop_closure": []}
        """Wall time of each keyframe's graph update (factors, iSAM2, estimate, marginals)
        and of each loop-closure attempt (``benchmarks/bench_graph.py`` reports them)."""
        self.keyframe_stamps_s: list[float] = []
        """Each keyframe's time, by keyframe index."""
        self.loops: list[tuple[int, int, np.ndarray]] = []
        """Each loop closure added: old keyframe, new keyframe, the matched (4, 4) motion of
        base_link from the old to the new."""
        self._travel_m: list[float] = []  # registered travel up to each keyframe
        self._keyframe_poses = np.zeros((0, 12))  # gtsam's extractPose3 rows, by keyframe
        self._last_loop_attempt_s = -np.inf
        self.loop_attempts = 0
        self.loop_closures = 0

    @property
    def mode(self) -> str:
        """``rtk``, ``lidar``, ``dead_reckoning`` or ``lost`` (module docstring)."""
        if not self.aligned or self.imu_silent:
            return "lost"
        if self._rtk_now and self.stamp_s - self._last_gnss_factor_s <= self.gnss_timeout_s:
            return "rtk"
        if self._failures_in_a_row >= self.max_failed_registrations:
            return "lost"
        if float(np.sqrt(max(self.P[0, 0], self.P[1, 1]))) > self.lost_sigma_m:
            return "lost"
        if self.stamp_s - self._last_registration_s <= 0.5:
            return "lidar"
        return "dead_reckoning"

    def _route(self, message: Any) -> None:
        """IMU, GNSS, LiDAR; wheel odometry only for the alignment."""
        if isinstance(message, LidarScan):
            self._on_scan(message)
        else:
            super()._route(message)

    # ---------------------------------------------------------------------------------------

    def _imu_params(self) -> gtsam.PreintegrationCombinedParams:
        params = gtsam.PreintegrationCombinedParams.MakeSharedU(float(-self.gravity[2]))
        params.setAccelerometerCovariance(np.eye(3) * self.accel_noise_density**2)
        params.setGyroscopeCovariance(np.eye(3) * self.gyro_noise_density**2)
        params.setIntegrationCovariance(np.eye(3) * 1e-8)
        params.setBiasAccCovariance(np.eye(3) * self.accel_bias_random_walk**2)
        params.setBiasOmegaCovariance(np.eye(3) * self.gyro_bias_random_walk**2)
        return params

    def _bias(self) -> gtsam.imuBias.ConstantBias:
        return gtsam.imuBias.ConstantBias(self.ba.copy(), self.bg.copy())

    def _start_graph(self) -> None:
        """The first keyframe, with the alignment's state and covariance as priors."""
        self._anchor(0)
        self._pim = gtsam.PreintegratedCombinedMeasurements(self._imu_params(), self._bias())
        self._keyframe_s = self.stamp_s
        self._keyframe_pose = (self.p.copy(), quat_to_matrix(self.q))
        self.keyframe_clouds = [np.zeros((0, 3), np.float32)]  # aligned before any sweep
        self.keyframe_stamps_s = [self.stamp_s]
        self._travel_m = [0.0]
        self._graph_ready = True

    def _anchor(self, k: int) -> None:
        """Keyframe ``k`` into the graph with the filter's state and covariance as priors."""
        R = quat_to_matrix(self.q)
        pose_cov = np.zeros((6, 6))  # gtsam's Pose3 tangent: rotation, then translation (body)
        pose_cov[:3, :3] = self.P[_TH, _TH]
        pose_cov[3:, 3:] = R.T @ self.P[_P, _P] @ R
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        graph.add(
            gtsam.PriorFactorPose3(
                X(k), _pose3(self.p, self.q), gtsam.noiseModel.Gaussian.Covariance(pose_cov)
            )
        )
        graph.add(
            gtsam.PriorFactorVector(
                V(k), self.v.copy(), gtsam.noiseModel.Gaussian.Covariance(self.P[_V, _V])
            )
        )
        bias_cov = np.zeros((6, 6))
        bias_cov[:3, :3] = self.P[_BA, _BA]
        bias_cov[3:, 3:] = self.P[_BG, _BG]
        graph.add(
            gtsam.PriorFactorConstantBias(
                B(k), self._bias(), gtsam.noiseModel.Gaussian.Covariance(bias_cov)
            )
        )
        values.insert(X(k), _pose3(self.p, self.q))
        values.insert(V(k), self.v.copy())
        values.insert(B(k), self._bias())
        self.isam.update(graph, values)

    def _update(
        self,
        j: int,
        graph: gtsam.NonlinearFactorGraph | None = None,
        values: gtsam.Values | None = None,
        remove: list[int] | None = None,
    ) -> gtsam.ISAM2Result | None:
        """``isam.update``; None if iSAM2 could not solve and the graph was started again.

        gtsam raises (IndeterminantLinearSystemException, a RuntimeError) when the Bayes
        tree cannot be eliminated: seen once, with a Huber kernel all but switching off a
        swapped tag's factors. A run must not die of it: the graph starts again at keyframe
        ``j`` from the filter's state and covariance (the IMU propagated from the last
        solved keyframe), the keyframes before it kept as they were last optimised (for the
        map; loop closures look only within the new graph).
        """
        try:
            if graph is None:
                return self.isam.update()
            return self.isam.update(graph, values or gtsam.Values(), remove or [])
        except RuntimeError:
            self.graph_restarts += 1
            self._frozen_poses = self._keyframe_poses[:j].copy()
            self._first_keyframe = j
            self.isam = _new_isam()
            self._chain_factors = {}
            self._anchor(j)
            self._on_graph_restart()
            return None

    def _on_graph_restart(self) -> None:
        """What a subclass forgets when the graph starts again (nothing here)."""

    def _on_imu(self, sample: ImuSample) -> None:
        was_aligned = self.aligned
        before = self.stamp_s
        super()._on_imu(sample)
        if not (was_aligned and self._graph_ready and self.stamp_s > before):
            return
        assert self._pim is not None
        dt = min(self.stamp_s - before, 0.1)
        self._pim.integrateMeasurement(
            np.asarray(self.accel_mps2, float),  # the filter's, spikes replaced
            np.asarray(self.gyro_radps, float),
            dt,
        )

    def _on_wheels(self, message: WheelOdometry) -> None:
        if not self.aligned:
            super()._on_wheels(message)  # standstill detection for the alignment only

    def _on_gnss(self, fix: GnssFix) -> None:
        if not self.aligned:
            super()._on_gnss(fix)
            if self.aligned:
                self._start_graph()
            return
        if not self.use_gnss:
            return
        fixed = fix.quality == FixQuality.RTK_FIXED
        if not fixed and fix.stamp_s >= self._last_gnss_factor_s:
            # The receiver says it has no RTK now: the mode leaves rtk at once rather than
            # gnss_timeout_s after the last GNSS factor (1.9 s measured), as the EKF does.
            self._rtk_now = False
        if fix.quality == FixQuality.NONE:
            return
        enu = geodetic_to_enu(
            fix.latitude_deg, fix.longitude_deg, fix.height_m, self.context.geodetic_origin
        )
        sigma = np.maximum(np.asarray(fix.sigma_enu_m, dtype=float), self.gnss_sigma_floor_m)
        if not (np.all(np.isfinite(enu)) and np.all(np.isfinite(sigma))):
            return
        self._check_against(
            fix.stamp_s, enu, self.believed_sd_m(fix.quality, fix.sigma_enu_m), fixed
        )
        if fixed:  # factors from RTK fixed fixes only
            self._rtk_now = True
            self._fix = (float(fix.stamp_s), np.asarray(enu, float), fix.sigma_enu_m)

    def _check_against(
        self, stamp_s: float, enu: np.ndarray, sd_m: np.ndarray, fixed: bool
    ) -> None:
        """A fix the estimate does not explain: state the disagreement, then believe the fix.

        ``sd_m``: the fix's SD as believed (:meth:`GnssInsEkf.believed_sd_m`).

        The GNSS factors' Huber kernel takes a fix metres off as an outlier, so after a kidnap
        the graph kept the odometry's pose 1.3 m off while stating centimetres. While a fix
        is outside the 99.9 % region of the two, the stated covariance covers the
        disagreement (as the EKF's does); held for ``gnss_disagreement_s`` by RTK fixed
        fixes, the next GNSS factor is Gaussian, and the graph moves onto the fixes. Float
        and standalone fixes only doubt (they are decimetres to metres off, and make no
        factor): after a kidnap while the receiver had no RTK they kept the graph from
        stating centimetres 1 m off for the 4.5 s until RTK returned.
        """
        antenna = self.p + quat_to_matrix(self.q) @ self.lever_arm_m
        off = (enu - antenna)[:2]
        stated = self.stated_covariance()
        var = max(stated[0, 0], stated[1, 1]) - self._disputed_var_m2 + float(np.max(sd_m[:2])) ** 2
        if float(off @ off) <= GATE_CHI2_2DOF * var:
            self._disputed_var_m2 = 0.0
            self._disagree_since_s = None
            if fixed:
                self._agreed_s = stamp_s
            return
        self._disputed_var_m2 = 0.5 * float(off @ off)
        if not fixed:
            return
        if self._disagree_since_s is None:
            self._disagree_since_s = stamp_s
        self._fix_robust = stamp_s - self._disagree_since_s < self.gnss_disagreement_s

    # ---------------------------------------------------------------------------------------

    def _on_scan(self, scan: LidarScan) -> None:
        if not self._graph_ready or len(scan.points_m) < 50:
            return
        end_s = scan.stamp_s + scan.sweep_duration_s
        if end_s > self.stamp_s + 0.05:
            return  # the IMU has not reached the sweep's end yet
        R = quat_to_matrix(self.q)
        predicted = np.eye(4)
        if self._previous_sweep is not None:
            predicted = relative_motion(*self._previous_sweep, self.p, R)
        motion = self._odometry.register(scan, predicted)
        self._previous_sweep = (self.p.copy(), R)
        sweep_before_s, self._last_sweep_s = self._last_sweep_s, self.stamp_s
        if motion is None:
            return
        if self.stamp_s - sweep_before_s > self.max_scan_gap_s:
            # Not registered across a gap (max_scan_gap_s): the IMU alone bridges it.
            self._since_keyframe_valid = False
            motion = predicted
        elif np.linalg.norm(motion[:3, 3] - predicted[:3, 3]) > self.registration_gate_m:
            # Either the registration failed or the robot was moved between two sweeps (a
            # kidnap, a slide: the IMU did not see it); until a fix or a tag says which, the
            # stated covariance covers the move the LiDAR saw, per axis: at least that far
            # (1 m kidnaps: 0.98 m seen on one orchard, 0.41 m on another).
            jump_m = motion[:2, 3] - predicted[:2, 3]
            self._gap_var_m2 += float(jump_m @ jump_m)
            self.failed_registrations += 1
            self._failures_in_a_row += 1
            refused = [*self._failed_registrations_s.items(), (self.stamp_s, sweep_before_s)]
            self._failed_registrations_s = dict(refused[-10:])
            self._since_keyframe_valid = False
            motion = predicted
        else:
            self.registrations += 1
            self._failures_in_a_row = 0
            self._last_registration_s = self.stamp_s
        self._since_keyframe = self._since_keyframe @ motion
        if self._since_keyframe_valid:
            # Between keyframes the horizontal position is the last keyframe's carried by the
            # registered motion (the IMU alone drifts decimetres in a keyframe interval); the
            # attitude, height and velocity stay the IMU's (a 16-line scan holds roll, pitch
            # and height poorly).
            p_keyframe, R_keyframe = self._keyframe_pose
            self.p[:2] = (p_keyframe + R_keyframe @ self._since_keyframe[:3, 3])[:2]
            self._previous_sweep = (self.p.copy(), R)
        travelled = float(np.linalg.norm(self._since_keyframe[:3, 3]))
        turned = float(
            np.arccos(np.clip(0.5 * (np.trace(self._since_keyframe[:3, :3]) - 1), -1, 1))
        )
        if (
            travelled >= self.keyframe_distance_m
            or turned >= self.keyframe_angle_rad
            or self.stamp_s - self._keyframe_s >= self.keyframe_interval_s
        ):
            cloud = voxel_downsample(self._odometry.frame_m, self.map_voxel_m)
            self.keyframe_clouds.append(cloud.astype(np.float32))
            self._travel_m.append(self._travel_m[-1] + travelled)
            self.keyframe_stamps_s.append(self.stamp_s)
            self._add_keyframe()

    def _add_keyframe(self) -> None:
        assert self._pim is not None
        tic = time.perf_counter()
        i, j = self.keyframes, self.keyframes + 1
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        graph.add(gtsam.CombinedImuFactor(X(i), V(i), X(j), V(j), B(i), B(j), self._pim))
        chained = 1  # the factors from keyframe i to j (the IMU's; the odometry's)
        if self._since_keyframe_valid:
            t = self.odometry_translation_sd_m
            yaw = self.odometry_yaw_sd_rad
            sigmas = np.array([10 * yaw, 10 * yaw, yaw, t, t, 4 * t])
            relative = gtsam.Pose3(self._since_keyframe)
            graph.add(gtsam.BetweenFactorPose3(X(i), X(j), relative, _huber(sigmas, self.huber_k)))
            chained = 2
        moved = False
        if self._fix is not None:
            fix_s, enu, reported = self._fix
            sigma = np.maximum(np.asarray(reported, dtype=float), self.gnss_sigma_floor_m)
            age = self.stamp_s - fix_s
            if -0.05 <= age <= self.gnss_timeout_s:
                measured = enu + self.v * max(age, 0.0)
                moved = not self._fix_robust
                noise = (
                    _huber(sigma, self.huber_k)
                    if self._fix_robust
                    else gtsam.noiseModel.Diagonal.Sigmas(sigma)
                )
                graph.add(gtsam.GPSFactorArm(X(j), measured, self.lever_arm_m.copy(), noise))
                self._fix_robust = True
                self.gnss_factors += 1
                self._last_gnss_factor_s = self.stamp_s
                self._fix = None
                # The stated covariance's consider terms (the base filter's) count from the
                # last fix taken: without this the odometry-scale term grew with all the
                # distance driven (0.42 m stated after 20 m under RTK, NEES 0.14).
                self._fix_sd_m = self.believed_sd_m(FixQuality.RTK_FIXED, reported)
                self._travel_since_fix_m = 0.0
                self._gap_var_m2 = 0.0
        values.insert(X(j), _pose3(self.p, self.q))
        values.insert(V(j), self.v.copy())
        values.insert(B(j), self._bias())
        self._extra_factors(j, graph, values)
        result = self._update(j, graph, values)
        if result is None:  # started again at j: nothing to cut or iterate
            moved = False
        else:
            self._chain_factors[j] = list(result.getNewFactorsIndices())[:chained]
            self._chain_factors.pop(j - CUT_KEYFRAMES_BACK, None)  # seen within seconds
            if moved:
                self._cut_chain(j, self._agreed_s)
            elif self._cut_after_s is not None:  # a subclass's evidence of a move
                self._cut_chain(j, self._cut_after_s)
                moved = True
        self._cut_after_s = None
        for _ in range(GNSS_JUMP_ITERATIONS if moved else 0):
            self._update(j)
        rotation = self._take_estimate(j)
        self._residual_var_m2 = (
            self._odometry_residual_var_m2(i, j)
            if self._since_keyframe_valid and i >= self._first_keyframe
            else 0.0
        )
        self.keyframes = j
        self._keyframe_s = self.stamp_s
        self._since_keyframe = np.eye(4)
        self._since_keyframe_valid = True
        self.timings_s["keyframe"].append(time.perf_counter() - tic)
        tic = time.perf_counter()
        attempts = self.loop_attempts
        if self._close_loop(j):
            rotation = self._take_estimate(j)
        if self.loop_attempts > attempts:
            self.timings_s["loop_closure"].append(time.perf_counter() - tic)
        self._previous_sweep = (self.p.copy(), rotation)
        self._keyframe_pose = (self.p.copy(), rotation)

    def _odometry_residual_var_m2(self, i: int, j: int) -> float:
        """Doubt from the newest odometry factor's residual (0 if it is within its noise).

        The optimised motion from keyframe ``i`` to ``j`` against the registered one: a
        graph that leaves the odometry far from what it measured (the IMU factor with a
        velocity the first tag sightings moved, pulling a keyframe 0.22 m behind while its
        marginals said 8 cm) has a doubtful newest keyframe. Outside the 99.9 % region of
        the factor's horizontal noise, the stated covariance covers the residual (half its
        square per axis) until the next keyframe.
        """
        optimised = np.linalg.inv(self._keyframe_matrix(i)) @ self._keyframe_matrix(j)
        residual_m = optimised[:2, 3] - self._since_keyframe[:2, 3]
        squared = float(residual_m @ residual_m)
        if squared <= GATE_CHI2_2DOF * self.odometry_translation_sd_m**2:
            return 0.0
        return 0.5 * squared

    def _model_error_var_m2(self) -> np.ndarray:
        """The base filter's terms, plus the newest keyframe's odometry residual."""
        return super()._model_error_var_m2() + np.array(
            [self._residual_var_m2, self._residual_var_m2, 0.0]
        )

    def _cut_chain(self, j: int, after_s: float) -> None:
        """Unlink the keyframes between which the robot was moved (a kidnap, a slide).

        The interval cut is the one after ``after_s``, the latest time the estimate was
        known right (``j``: the newest keyframe). The graph moves onto fixes it disagreed
        with (``_check_against``): the robot was moved between the last fix it explained and
        the first it did not. The IMU and odometry factors across that keyframe interval say
        it was not, and the graph spread the jump over velocities and biases (after a 1 m
        kidnap, 0.5 m/s of velocity error and 0.2 m swings at 2 cm stated for seconds). They
        are replaced by what a move leaves: the biases' random walk, the attitude to 0.05
        rad, the velocity to 1 m/s, the position free (10 m).
        """
        stamps = np.asarray(self.keyframe_stamps_s)
        k = max(int(np.searchsorted(stamps, after_s, side="right")), 1)
        if k not in self._chain_factors:
            return
        dt_s = max(float(stamps[k] - stamps[k - 1]), 1e-3)
        walk = np.r_[
            np.full(3, self.accel_bias_random_walk), np.full(3, self.gyro_bias_random_walk)
        ]
        estimate = self.isam.calculateEstimate()
        turn = estimate.atPose3(X(k - 1)).rotation().between(estimate.atPose3(X(k)).rotation())
        graph = gtsam.NonlinearFactorGraph()
        graph.add(
            gtsam.BetweenFactorConstantBias(
                B(k - 1),
                B(k),
                gtsam.imuBias.ConstantBias(),
                gtsam.noiseModel.Diagonal.Sigmas(walk * np.sqrt(dt_s)),
            )
        )
        graph.add(
            gtsam.BetweenFactorPose3(
                X(k - 1),
                X(k),
                gtsam.Pose3(turn, np.zeros(3)),
                gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, 0.05), np.full(3, 10.0)]),
            )
        )
        graph.add(
            gtsam.BetweenFactorVector(
                V(k - 1), V(k), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 1.0)
            )
        )
        self._update(j, graph, gtsam.Values(), self._chain_factors.pop(k))
        self.chain_cuts += 1

    def _take_estimate(self, j: int) -> np.ndarray:
        """The state and covariance from the graph's estimate of keyframe ``j``; its rotation.

        The IMU pre-integration restarts there, with the estimated bias.
        """
        estimate = self.isam.calculateEstimate()
        self._keyframe_poses = self._poses_of(estimate)
        pose = estimate.atPose3(X(j))
        bias = estimate.atConstantBias(B(j))
        self.p = np.asarray(pose.translation(), float)
        rotation = np.asarray(pose.rotation().matrix(), float)
        self.q = matrix_to_quat(rotation)
        self.v = np.asarray(estimate.atVector(V(j)), float)
        self.ba = np.asarray(bias.accelerometer(), float)
        self.bg = np.asarray(bias.gyroscope(), float)
        try:
            pose_cov = self.isam.marginalCovariance(X(j))
            velocity_cov = self.isam.marginalCovariance(V(j))
            bias_cov = self.isam.marginalCovariance(B(j))
        except RuntimeError:
            # gtsam's IndeterminantLinearSystemException: the Bayes tree is too poorly
            # conditioned to invert here (seen once, with a Huber kernel nearly switching off
            # a swapped tag's factors). The estimate stands; the propagated covariance is kept.
            self.marginal_failures += 1
        else:
            P = np.zeros((15, 15))
            P[_TH, _TH] = pose_cov[:3, :3]
            P[_P, _P] = rotation @ pose_cov[3:, 3:] @ rotation.T
            P[_P, _TH] = rotation @ pose_cov[3:, :3]
            P[_TH, _P] = P[_P, _TH].T
            P[_V, _V] = velocity_cov
            P[_BA, _BA] = bias_cov[:3, :3]
            P[_BG, _BG] = bias_cov[3:, 3:]
            self.P = 0.5 * (P + P.T)
        assert self._pim is not None
        self._pim.resetIntegrationAndSetBias(bias)
        return rotation

    def _poses_of(self, estimate: gtsam.Values) -> np.ndarray:
        """(keyframes, 12) gtsam's extractPose3 rows of every keyframe, by keyframe index.

        Those before the graph's first keyframe (after a restart) as last optimised. Only
        the keyframes' (``X``) rows: a subclass's graph can hold other poses (tags, mounts).
        """
        keys = np.asarray(gtsam.utilities.allPose3s(estimate).keys(), dtype=np.uint64)
        keyframe = (keys >> np.uint64(56)) == np.uint64(ord("x"))
        rows = gtsam.utilities.extractPose3(estimate)[keyframe]
        return np.vstack([self._frozen_poses, rows])

    def _keyframe_matrix(self, k: int) -> np.ndarray:
        """(4, 4) keyframe ``k``'s optimised pose (base_link in the map frame)."""
        row = self._keyframe_poses[k]
        T = np.eye(4)
        T[:3, :3] = row[:9].reshape(3, 3)
        T[:3, 3] = row[9:]
        return T

    def _close_loop(self, j: int) -> bool:
        """Try a loop closure from keyframe ``j`` (module docstring); True if one was added."""
        if self.stamp_s - self._last_loop_attempt_s < self.loop_interval_s:
            return False
        travel = np.asarray(self._travel_m)
        xy = self._keyframe_poses[:, 9:11]
        old = np.flatnonzero(travel <= travel[j] - self.loop_min_travel_m)
        old = old[old >= self._first_keyframe]  # in the graph
        if not len(old):
            return False
        distance = np.linalg.norm(xy[old] - xy[j], axis=1)
        # Yaw of each keyframe (extractPose3 rows: R row-major, then t).
        yaws = np.arctan2(self._keyframe_poses[:, 3], self._keyframe_poses[:, 0])
        turned = np.abs(wrap_angle(yaws[old] - yaws[j]))
        distance[turned > self.loop_max_turn_rad] = np.inf
        if distance.min() > self.loop_radius_m:
            return False
        self._last_loop_attempt_s = self.stamp_s
        self.loop_attempts += 1
        k = int(old[np.argmin(distance)])
        n = self.loop_submap_keyframes
        submap = range(max(0, k - n), min(int(old[-1]), k + n) + 1)  # old: a prefix
        target = np.concatenate([self._in_map(m, self.keyframe_clouds[m]) for m in submap], axis=0)
        source = self._in_map(j, voxel_downsample(self.keyframe_clouds[j], 0.25))
        if len(source) < 50 or len(target) < 50:
            return False
        match = icp(
            source,
            voxel_downsample(target, 0.2),
            max_iterations=self.loop_max_iterations,
            max_correspondence_m=1.0,
            levelled=True,
        )
        if not (
            match.converged
            and match.residual_m <= self.loop_max_residual_m
            and match.inlier_fraction >= self.loop_min_inlier_fraction
        ):
            return False
        correction = np.eye(4)
        correction[:3, :3] = match.rotation
        correction[:3, 3] = match.translation_m
        relative = np.linalg.inv(self._keyframe_matrix(k)) @ correction @ self._keyframe_matrix(j)
        t, yaw = self.loop_translation_sd_m, self.loop_yaw_sd_rad
        sigmas = np.array([10 * yaw, 10 * yaw, yaw, t, t, 4 * t])
        graph = gtsam.NonlinearFactorGraph()
        graph.add(
            gtsam.BetweenFactorPose3(
                X(k), X(j), gtsam.Pose3(relative), _huber(sigmas, self.huber_k)
            )
        )
        if self._update(j, graph, gtsam.Values()) is None:
            return False
        for _ in range(3):  # as LIO-SAM: a few more iterations after a loop closure
            self._update(j)
        self.loop_closures += 1
        self.loops.append((k, j, relative))
        return True

    def _in_map(self, k: int, cloud: np.ndarray) -> np.ndarray:
        """Keyframe ``k``'s ``cloud`` (base_link) in the map frame at its optimised pose."""
        T = self._keyframe_matrix(k)
        return np.asarray(cloud, float) @ T[:3, :3].T + T[:3, 3]

    def keyframe_map(self) -> np.ndarray:
        """(N, 3) the pose-graph map: every keyframe's sweep at its optimised pose, thinned.

        In the map frame; one point per ``map_voxel_m`` voxel. Empty before any keyframe.
        """
        if not self._graph_ready:
            return np.zeros((0, 3))
        self._keyframe_poses = self._poses_of(self.isam.calculateEstimate())
        clouds = [self._in_map(k, c) for k, c in enumerate(self.keyframe_clouds) if len(c)]
        if not clouds:
            return np.zeros((0, 3))
        return voxel_downsample(np.concatenate(clouds, axis=0), self.map_voxel_m)

    def _extra_factors(
        self, j: int, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values
    ) -> None:
        """Factors a subclass adds to keyframe ``j`` (none here)."""


class LioSamGnss(LioSam):
    """:class:`LioSam` with a GNSS factor for each keyframe that has an RTK-fixed fix."""

    name = "lio_sam_gnss"
    use_gnss = True


def _new_isam() -> gtsam.ISAM2:
    """iSAM2 as LIO-SAM sets it: relinearise past 0.1, every update."""
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.1)
    params.relinearizeSkip = 1
    return gtsam.ISAM2(params)


def tag_pose_in_world(centre_m: np.ndarray, normal_xy: np.ndarray) -> gtsam.Pose3:
    """A vertical tag's frame in the world: x right (seen from the front), y up, z out.

    The frame :class:`~nav_stack.perception.apriltag.TagDetection` gives a tag's pose in.
    """
    z = np.array([normal_xy[0], normal_xy[1], 0.0])
    z /= np.linalg.norm(z)
    y = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z)
    return gtsam.Pose3(gtsam.Rot3(np.column_stack([x, y, z])), np.asarray(centre_m, float))


def tag_corners_in_world(tag: gtsam.Pose3, size_m: float) -> np.ndarray:
    """(4, 3) corners of a tag's black square in the world, in the detector's order.

    Top-left, top-right, bottom-right, bottom-left as the tag is read from the front (the
    order of :attr:`~nav_stack.perception.apriltag.TagDetection.corners_px`).
    """
    h = 0.5 * size_m
    local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    return local @ tag.rotation().matrix().T + tag.translation()


def _tag_key(tag_id: int) -> int:
    """The graph key of a surveyed tag's pose."""
    return gtsam.symbol("t", tag_id)


def _mount_key(index: int) -> int:
    """The graph key of a camera's mount (the optical frame on the body)."""
    return gtsam.symbol("m", index)


@dataclass(frozen=True)
class _Sighting:
    """A tag sighting waiting for the next keyframe (:meth:`AprilLioSam._extra_factors`)."""

    stamp_s: float  # the frame's time
    keyframe: int  # the keyframe it attaches to
    tag_id: int
    corners_px: np.ndarray  # (4, 2) undistorted
    motion: gtsam.Pose3  # the body at the frame, in the keyframe's body frame
    mount: gtsam.Pose3  # the camera's believed mount
    calibration: gtsam.Cal3_S2
    sd_px: float  # the detector's noise on each corner


@dataclass(frozen=True)
class _FrameView:
    """What the estimate was when a camera frame came: its sightings are checked against it."""

    stamp_s: float  # the frame's time
    keyframe: int  # the keyframe the sightings attach to
    motion: gtsam.Pose3  # the body at the frame, in that keyframe's body frame
    mount: gtsam.Pose3  # the camera's optical frame on the body (the robot's calibration)
    viewer: gtsam.Pose3  # the camera in the map
    sigma_m: float  # the larger horizontal sigma the gate allows for (the doubt's too)
    sigma_p_m: float  # the graph's own (its marginals)
    calibration: gtsam.Cal3_S2
    matrix: np.ndarray  # the believed camera matrix and distortion (undistortion)
    distortion: np.ndarray


class AprilLioSam(LioSam):
    """:class:`LioSam` with AprilTag factors (the tag study's April-LIO-SAM).

    Each surveyed tag is a ``Pose3`` landmark with a prior at its surveyed pose (the survey's
    stated accuracy: ``tag_survey_sd_m`` per axis for the centre, ``tag_survey_yaw_sd_rad``
    for the facing, ``tag_plumb_sd_rad`` for the plate's tilt), and each camera's mount is a
    ``Pose3`` variable with a prior at the robot's calibration (``camera_mount_sd_m``,
    ``camera_mount_sd_rad``). A tag detected in a camera frame (the detector's corners,
    undistorted with the intrinsics the robot believes) gives one factor on the last
    keyframe's pose, the mount and the tag for its four corners together
    (:mod:`~nav_stack.localization.tag_factors`: the detector's own corner noise, plus
    ``shared_pixel_sd_px`` that all four share, and a Huber kernel against wrong detections
    and swapped ids), through the body's motion from that keyframe to the frame (the
    registered LiDAR motion, then the IMU's over the last fraction of a sweep), added with
    the next keyframe. What every sighting shares (the mount, a tag's survey) is a variable
    once rather than a pixel noise counted at every corner of every sighting (four
    independent corner factors with a 3 px noise standing in for the mount and the survey
    averaged the mount's error away over the sightings of a standing robot, and made the
    detector's 0.1-0.3 px corners mislead more than OpenCV's 0.5-1.2 px ones).
    Reprojection factors rather than a relative-pose factor from the detector's PnP pose: a
    small tag seen square on has two nearly equal IPPE solutions (its tilt is all but
    unobservable), and the corners carry exactly what the image measured, their uncertainty
    growing with range and viewing angle by the projection itself. A tag not in the survey,
    seen past ``max_tag_range_m`` or more than ``max_view_angle_rad`` off its normal, or whose
    corners reproject worse than ``max_reprojection_px`` through the detector's pose, is not
    used; nor is one whose corners lie far from where the current estimate expects them
    (:meth:`_gate_offset_px`: a tag with a wrong id in the survey), so robustness does not rest
    on the kernel alone. A gated sighting makes the estimate doubt itself; sightings of
    several tags gated alike, or one after the registration refused a sweep, say the robot
    was moved: the gate widens, the graph is cut where it was moved and the tags pull it over
    (:meth:`_dispute`).

    Mode ``tag``: a tag factor within the last ``gnss_timeout_s`` (after ``rtk``).

    Args:
        context: Mounts, site and the tag map.
        tag_survey_sd_m: The survey's stated position accuracy per axis.
        tag_survey_yaw_sd_rad: Its stated facing accuracy.
        tag_plumb_sd_rad: How far from vertical a tag's plate may stand (its two tilts).
        camera_mount_sd_m: The camera calibration's stated accuracy per axis, translation
            (the Kalibr-style calibration of a field robot: about 1 cm).
        camera_mount_sd_rad: Its stated accuracy per axis, rotation (about 0.3 deg).
        shared_pixel_sd_px: The pixel error a sighting's four corners share that no variable
            models: the focal lengths calibrated to 0.2 % (about 1 px 400 px off the
            centre), the frame's stamp (5 ms at 1 m/s: 1 px at 3 m), the motion from the
            keyframe.
        tag_huber_px: A shift of a sighting's four corners past which its factor counts
            linearly (Huber), in pixels: far past the pixel noise, so that a robot some
            decimetres off is still pulled back by its tags, but a tag's error a wrong id
            gives (metres, so hundreds of pixels) weighs little.
        corner_refinement: The detector's corners (:class:`AprilTagDetector`): ``reference``
            (the AprilTag library's edge fit, 0.13 px RMS per axis) or ``opencv`` (0.64 px).
        tag_gate_px: Smallest gate on a sighting's corners against where the estimate
            expects them (:meth:`_gate_offset_px`).
        tag_dispute_tags: Different tags whose gated sightings must agree before the
            estimate doubts itself (:meth:`_dispute`).
        tag_dispute_s: How long a gated sighting counts towards a dispute.
        tag_dispute_spread_m: How far from their mean the offsets those sightings put the
            robot at may lie and still agree (the detector's pose at 5-8 m is decimetres
            off in range).
        max_tag_range_m: Farthest tag used.
        max_view_angle_rad: Most oblique view used.
        max_reprojection_px: Largest RMS reprojection error of the four corners.
        **params: :class:`LioSam`'s parameters.
    """

    name = "april_lio_sam"

    def __init__(
        self,
        context: NavContext,
        tag_survey_sd_m: float = 0.01,
        tag_survey_yaw_sd_rad: float = 0.06,
        tag_plumb_sd_rad: float = 0.02,
        camera_mount_sd_m: float = 0.01,
        camera_mount_sd_rad: float = float(np.radians(0.3)),
        shared_pixel_sd_px: float = 1.0,
        tag_huber_px: float = 20.0,
        corner_refinement: str = "reference",
        tag_gate_px: float = 60.0,
        tag_dispute_tags: int = 2,
        tag_dispute_s: float = 10.0,
        tag_dispute_spread_m: float = 0.5,
        max_tag_range_m: float = 8.0,
        max_view_angle_rad: float = float(np.radians(60.0)),
        max_reprojection_px: float = 1.5,
        **params: Any,
    ) -> None:
        require_positive(
            tag_survey_sd_m=tag_survey_sd_m,
            tag_survey_yaw_sd_rad=tag_survey_yaw_sd_rad,
            tag_plumb_sd_rad=tag_plumb_sd_rad,
            camera_mount_sd_m=camera_mount_sd_m,
            camera_mount_sd_rad=camera_mount_sd_rad,
            shared_pixel_sd_px=shared_pixel_sd_px,
            tag_huber_px=tag_huber_px,
            tag_gate_px=tag_gate_px,
            tag_dispute_tags=tag_dispute_tags,
            tag_dispute_s=tag_dispute_s,
            tag_dispute_spread_m=tag_dispute_spread_m,
            max_tag_range_m=max_tag_range_m,
            max_view_angle_rad=max_view_angle_rad,
            max_reprojection_px=max_reprojection_px,
        )
        self.tag_survey_sd_m = tag_survey_sd_m
        self.tag_survey_yaw_sd_rad = tag_survey_yaw_sd_rad
        self.camera_mount_sd_m = camera_mount_sd_m
        self.camera_mount_sd_rad = camera_mount_sd_rad
        self.shared_pixel_sd_px = shared_pixel_sd_px
        self.tag_gate_px = tag_gate_px
        self.tag_dispute_tags = tag_dispute_tags
        self.tag_dispute_s = tag_dispute_s
        self.tag_dispute_spread_m = tag_dispute_spread_m
        self.max_tag_range_m = max_tag_range_m
        self.max_view_angle_rad = max_view_angle_rad
        self.max_reprojection_px = max_reprojection_px
        tags = context.tag_map
        self._detector = None
        if tags is not None:
            self._detector = AprilTagDetector(
                tags.size_m, tags.family, corner_refinement=corner_refinement
            )
        self._detecting = ThreadPoolExecutor(1, thread_name_prefix="apriltag")
        self._bounds: dict[tuple[int, int, bytes, bytes], tuple[float, float, float, float]] = {}
        self._tag_pose: dict[int, gtsam.Pose3] = {}
        self._corners: dict[int, np.ndarray] = {}
        self._normal: dict[int, np.ndarray] = {}
        self._corners_in_tag_m = np.zeros((4, 3))
        if tags is not None:
            for tag_id, centre, normal in zip(
                tags.tag_id, tags.centre_xyz_m, tags.normal_xy, strict=True
            ):
                pose = tag_pose_in_world(centre, normal)
                self._tag_pose[int(tag_id)] = pose
                self._corners[int(tag_id)] = tag_corners_in_world(pose, tags.size_m)
                self._normal[int(tag_id)] = pose.rotation().matrix()[:, 2]
            self._corners_in_tag_m = tag_corners_in_world(gtsam.Pose3(), tags.size_m)
        self._surveyed_ids = list(self._corners)
        self._surveyed_corners = np.array(list(self._corners.values())).reshape(-1, 4, 3)
        self._surveyed_normals = np.array(list(self._normal.values())).reshape(-1, 3)
        # The tag frame's tangent: rotations about x (right: tilt), y (up: the facing), z.
        self._tag_prior = gtsam.noiseModel.Diagonal.Sigmas(
            np.r_[tag_plumb_sd_rad, tag_survey_yaw_sd_rad, tag_plumb_sd_rad, [tag_survey_sd_m] * 3]
        )
        self._mount_prior = gtsam.noiseModel.Diagonal.Sigmas(
            np.r_[[camera_mount_sd_rad] * 3, [camera_mount_sd_m] * 3]
        )
        self._mount_index: dict[bytes, int] = {}  # a camera's believed mount: its variable
        self.tag_huber_px = tag_huber_px
        super().__init__(context, **params)

    def reset(self) -> None:
        """Unaligned, no graph, no tag seen."""
        super().reset()
        for detecting, _ in getattr(self, "_frames", []):  # started before: finish, forget
            detecting.result()
        self._frames: list[tuple[Future[list[TagDetection]], _FrameView]] = []
        self._landmarks: set[int] = set()
        self._mounts: set[int] = set()  # the mounts' variables in the graph
        self._pending: list[_Sighting] = []  # sightings for the next keyframe
        self._pending_tags: set[int] = set()
        self._last_tag_factor_s = -np.inf
        self.timings_s["tag_detection"] = []
        self.tag_factors = 0
        self.tags_refused = 0
        self.tags_gated = 0
        self.frames_not_detected = 0
        self._gated_offsets: dict[int, tuple[float, np.ndarray]] = {}  # tag: stamp, offset
        self._tag_doubt_var_m2 = 0.0  # per axis, stated (_dispute)
        self._tag_disputed = False  # several tags agree on it: the gate widens
        self._tag_agreed_s = -np.inf  # the latest sighting that agreed with the estimate
        self._disputed_from_s = np.inf  # the first gated sighting of the dispute
        self._cut_for_dispute = False  # the graph was cut for the current dispute
        self.tag_disputes = 0
        """Times sightings of different surveyed tags disagreed with the estimate alike."""

    @property
    def mode(self) -> str:
        """``rtk``, ``tag``, then :class:`LioSam`'s modes.

        Not ``tag`` while the estimate doubts itself: sightings disagree with it
        (:meth:`_dispute`), or the registration refused a sweep no sighting has explained
        since (the robot may have been moved).
        """
        base = super().mode
        if base == "rtk" or not self.aligned:
            return base
        doubted = self._tag_doubt_var_m2 > 0.0 or self._refused_since_agreed()
        if self.stamp_s - self._last_tag_factor_s <= self.gnss_timeout_s and not doubted:
            return "tag"
        return base

    def _route(self, message: Any) -> None:
        """Camera frames too."""
        if isinstance(message, CameraFrame):
            self._on_camera(message)
        else:
            super()._route(message)

    def _on_camera(self, frame: CameraFrame) -> None:
        if self._detector is None or not self._graph_ready:
            return
        camera = _pose3(frame.extrinsics.translation_m, frame.extrinsics.quat_wxyz)
        intrinsics = frame.intrinsics
        matrix = intrinsics.matrix()
        distortion = np.asarray(intrinsics.distortion, dtype=float)
        calibration = gtsam.Cal3_S2(
            intrinsics.fx_px, intrinsics.fy_px, 0.0, intrinsics.cx_px, intrinsics.cy_px
        )
        # Where the body is in the last keyframe's frame: the registered LiDAR motion since
        # the keyframe, then the IMU's short motion since the last sweep (the IMU alone over a
        # whole keyframe interval drifts by decimetres).
        rotation_now = quat_to_matrix(self.q)
        since_sweep = np.eye(4)
        if self._previous_sweep is not None:
            since_sweep = relative_motion(*self._previous_sweep, self.p, rotation_now)
        viewer = _pose3(self.p, self.q).compose(camera)  # the camera in the map, now
        view = _FrameView(
            float(frame.stamp_s),
            self.keyframes,
            gtsam.Pose3(self._since_keyframe @ since_sweep),
            camera,
            viewer,
            self._gate_sigma_m(),
            float(np.sqrt(max(self.P[0, 0], self.P[1, 1]))),
            calibration,
            matrix,
            distortion,
        )
        # The frame before (detected meanwhile) is taken now: with the sightings pending
        # final, a frame in which every tag that could pass the gate is sighted already (or
        # none could) is not detected, as it could add nothing (most frames of a keyframe).
        self._take_detected()
        if not self._could_add(view, intrinsics.width_px, intrinsics.height_px):
            self.frames_not_detected += 1
            return
        self._frames.append((self._detecting.submit(self._detect, frame), view))

    def _could_add(self, view: _FrameView, width_px: int, height_px: int) -> bool:
        """Whether a tag not yet sighted this keyframe could pass :meth:`_gate_offset_px`.

        A sighting's corners lie in the image (undistorted: within the bounds of its border's
        undistorted pixels); one whose expected corners are, on average, farther than the
        gate from those bounds, or behind the camera, is gated whatever the detector finds,
        and one facing too far away from every sight line in the image is refused, as is one
        past ``max_tag_range_m`` (with 0.5 m and four sigmas to spare). So a frame is
        detected only if it can add a sighting, unless a detection has the id of a tag the
        estimate expects out of sight (a wrong id, which the gate almost always refuses).
        """
        rotation = view.viewer.rotation().matrix()
        k = view.calibration
        u_lo, v_lo, u_hi, v_hi = self._undistorted_bounds(view, width_px, height_px)
        # Refused past max_view_angle_rad from its facing, whatever the sight line within
        # the image (the half-angle of the bounds' diagonal) is.
        rays = np.array(
            [
                [(u - k.px()) / k.fx(), (v - k.py()) / k.fy(), 1.0]
                for u in (u_lo, u_hi)
                for v in (v_lo, v_hi)
            ]
        )
        half_angle = float(np.max(np.arccos(1.0 / np.linalg.norm(rays, axis=1))))
        facing = -self._surveyed_normals @ rotation[:, 2] >= np.cos(
            min(self.max_view_angle_rad + half_angle, np.pi)
        )
        unsighted = facing.copy()  # and not sighted yet (looked up for the facing ones only)
        for index in np.flatnonzero(facing):
            unsighted[index] = self._surveyed_ids[index] not in self._pending_tags
        if not unsighted.any():
            return False
        corners_c = (self._surveyed_corners[unsighted] - view.viewer.translation()) @ rotation
        depth = corners_c[..., 2]
        front = np.all(depth > 0.0, axis=1)
        if not front.any():
            return False
        corners_c, depth = corners_c[front], depth[front]
        u = k.fx() * corners_c[..., 0] / depth + k.px()
        v = k.fy() * corners_c[..., 1] / depth + k.py()
        du = np.maximum(np.maximum(u_lo - u, u - u_hi), 0.0)  # off the bounds, in pixels
        dv = np.maximum(np.maximum(v_lo - v, v - v_hi), 0.0)
        range_m = np.linalg.norm(corners_c.mean(axis=1), axis=1)
        gate_px = self._gate_px(range_m, k.fx(), view.sigma_m)
        within_range = range_m <= self.max_tag_range_m + 0.5 + 4.0 * view.sigma_m
        return bool(np.any((np.hypot(du, dv).mean(axis=1) <= gate_px) & within_range))

    def _undistorted_bounds(
        self, view: _FrameView, width_px: int, height_px: int
    ) -> tuple[float, float, float, float]:
        """Box around the image's border pixels once undistorted (2 px slack), cached."""
        key = (width_px, height_px, view.matrix.tobytes(), view.distortion.tobytes())
        if key not in self._bounds:
            u = np.linspace(0.0, width_px - 1.0, 65)
            v = np.linspace(0.0, height_px - 1.0, 37)
            border = np.concatenate(
                [
                    np.column_stack([u, np.zeros_like(u)]),
                    np.column_stack([u, np.full_like(u, height_px - 1.0)]),
                    np.column_stack([np.zeros_like(v), v]),
                    np.column_stack([np.full_like(v, width_px - 1.0), v]),
                ]
            )
            if np.any(view.distortion):
                border = cv2.undistortPoints(
                    border.reshape(-1, 1, 2), view.matrix, view.distortion, P=view.matrix
                ).reshape(-1, 2)
            lo, hi = border.min(axis=0) - 2.0, border.max(axis=0) + 2.0
            self._bounds[key] = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        return self._bounds[key]

    def _take_detected(self) -> None:
        """Take the sightings of the frames being detected (waits for them), in order."""
        for detecting, view in self._frames:
            self._take_sightings(detecting.result(), view)
        self._frames = []

    def _detect(self, frame: CameraFrame) -> list[TagDetection]:
        assert self._detector is not None
        tic = time.perf_counter()
        detections = self._detector.detect(frame)
        self.timings_s["tag_detection"].append(time.perf_counter() - tic)
        return detections

    def _take_sightings(self, detections: list[TagDetection], view: _FrameView) -> None:
        """Check a frame's detections against the estimate when it came; keep the sightings."""
        viewer, calibration, matrix, distortion = (
            view.viewer,
            view.calibration,
            view.matrix,
            view.distortion,
        )
        camera_rotation = viewer.rotation().matrix()
        for detection in detections:
            if detection.tag_id not in self._corners:
                self.tags_refused += 1
                continue
            if detection.tag_id in self._pending_tags:
                continue  # one sighting of a tag per keyframe (module docstring)
            # The viewing angle against the surveyed facing (the detector's own tilt can be
            # the mirrored IPPE solution).
            d = float(np.linalg.norm(detection.position_m))
            sight = camera_rotation @ detection.position_m / max(d, 1e-9)
            angle = np.arccos(min(1.0, max(0.0, -float(sight @ self._normal[detection.tag_id]))))
            if (
                d > self.max_tag_range_m
                or angle > self.max_view_angle_rad
                or detection.reprojection_px > self.max_reprojection_px
            ):
                self.tags_refused += 1
                continue
            corners = detection.corners_px.reshape(-1, 1, 2)
            if np.any(distortion):
                corners = cv2.undistortPoints(corners, matrix, distortion, P=matrix)
            offset_px, gate_px = self._gate_offset_px(
                corners.reshape(4, 2),
                self._corners[detection.tag_id],
                viewer,
                calibration,
                view.sigma_m,
            )
            if offset_px > gate_px:
                self.tags_gated += 1
                self._dispute(detection, view)
                continue
            if self._tag_doubt_var_m2:
                self._settle_dispute(detection, view)
            elif self._refused_since_agreed():
                self._doubt_after_refusal(detection, view)
            if not self._tag_doubt_var_m2:
                self._tag_agreed_s = view.stamp_s
            self._gated_offsets.clear()
            self._pending_tags.add(detection.tag_id)
            assert self._detector is not None
            self._pending.append(
                _Sighting(
                    view.stamp_s,
                    view.keyframe,
                    detection.tag_id,
                    corners.reshape(4, 2),
                    view.motion,
                    view.mount,
                    calibration,
                    self._detector.corner_sd_px(detection),
                )
            )

    def _sighting_offset(self, detection: TagDetection, view: _FrameView) -> np.ndarray:
        """(2,) where the tag is surveyed less where the sighting puts it, horizontally, m.

        The detector's pose of the tag through the camera as the estimate had it when the
        frame came: about how far the robot is from where the estimate says (a kidnap of
        1 m: about 1 m, in the direction it was moved).
        """
        measured = view.viewer.transformFrom(np.asarray(detection.position_m, float))
        surveyed = self._corners[detection.tag_id].mean(axis=0)
        return np.asarray(surveyed - measured, float)[:2]

    def _sighting_cov_m2(self, detection: TagDetection, view: _FrameView) -> np.ndarray:
        """(2, 2) covariance of :meth:`_sighting_offset` for a robot where the estimate is.

        The estimate's own, what every sighting shares (the camera mount's calibration, the
        tag's survey, ``shared_pixel_sd_px``, at the tag's range) and the detector's pose
        (its covariance, in the map: metres along the sight line of a far tag, centimetres
        across it).
        """
        range_m = float(np.linalg.norm(detection.position_m))
        shared_m2 = (
            (self.camera_mount_sd_rad * range_m) ** 2
            + self.camera_mount_sd_m**2
            + self.tag_survey_sd_m**2
            + (self.shared_pixel_sd_px * range_m / view.calibration.fx()) ** 2
        )
        cov = np.eye(2) * (view.sigma_p_m**2 + shared_m2)
        if detection.covariance is not None:
            rotation = view.viewer.rotation().matrix()
            cov += (rotation @ np.asarray(detection.covariance)[3:, 3:] @ rotation.T)[:2, :2]
        return cov

    def _dispute(self, detection: TagDetection, view: _FrameView) -> None:
        """A gated sighting of a surveyed tag: the estimate doubts itself.

        Its stated covariance covers the offset the sighting puts the robot at (half its
        square per axis, as a disputed fix's), so a robot moved (a kidnap, a slide) does not
        go on stating centimetres. One tag far from where the estimate expects it may be a
        wrong id in the survey: only when sightings of ``tag_dispute_tags`` different tags
        within ``tag_dispute_s`` put the robot off by about the same offset (within
        ``tag_dispute_spread_m`` of their mean), or one tag does after the LiDAR
        registration refused a sweep (two sensors saw the move), does the gate widen with the
        doubt, so that the next sightings reach the graph and pull the estimate over
        (:meth:`_settle_dispute` follows it there). A robot its doubt holds still sees the
        same tag again and again: without the refusal rule it waited there.
        """
        offset = self._sighting_offset(detection, view)
        self._gated_offsets[detection.tag_id] = (view.stamp_s, offset)
        self._tag_doubt_var_m2 = max(self._tag_doubt_var_m2, 0.5 * float(offset @ offset))
        recent = [
            (s, o)
            for s, o in self._gated_offsets.values()
            if view.stamp_s - s <= self.tag_dispute_s
        ]
        needed = 1 if self._refused_since_agreed() else self.tag_dispute_tags
        if self._tag_disputed or len(recent) < needed:
            return
        offsets = np.array([o for _, o in recent])
        if np.max(np.linalg.norm(offsets - offsets.mean(axis=0), axis=1)) > (
            self.tag_dispute_spread_m
        ):
            return
        self._begin_dispute(min(s for s, _ in recent))

    def _refused_since_agreed(self) -> bool:
        """Whether the registration refused a sweep since the latest sighting that agreed."""
        return any(s > self._tag_agreed_s for s in self._failed_registrations_s)

    def _doubt_after_refusal(self, detection: TagDetection, view: _FrameView) -> None:
        """A sighting the gate lets through after a refused sweep: was the robot moved?

        The refused sweep widened the gate (its move is in the stated covariance). A sighting
        the graph cannot explain (its offset outside the 99.9 % region of
        :meth:`_sighting_cov_m2`) confirms the move: the doubt is its offset, and the graph
        is cut where the sweep was refused (as for a dispute of several tags).
        """
        offset, agrees = self._sighting_agrees(detection, view)
        if agrees:
            return
        self._tag_doubt_var_m2 = 0.5 * float(offset @ offset)
        self._begin_dispute(view.stamp_s)

    def _begin_dispute(self, from_s: float) -> None:
        """The robot was moved (:meth:`_dispute`): the gate widens, the graph is to be cut."""
        self._tag_disputed = True
        self._cut_for_dispute = False
        self._disputed_from_s = from_s
        self.tag_disputes += 1

    def _sighting_agrees(
        self, detection: TagDetection, view: _FrameView
    ) -> tuple[np.ndarray, bool]:
        """:meth:`_sighting_offset`, and whether it agrees with the estimate.

        Agreeing: within the 99.9 % region of :meth:`_sighting_cov_m2` (the robot where the
        estimate says it is).
        """
        offset = self._sighting_offset(detection, view)
        cov = self._sighting_cov_m2(detection, view)
        return offset, float(offset @ np.linalg.solve(cov, offset)) <= GATE_CHI2_2DOF

    def _moved_after_s(self) -> float:
        """When the robot was last known where the estimate put it, before a dispute.

        The last sighting that agreed; or, if the LiDAR registration refused a sweep between
        it and the dispute's first sighting (a robot moved between two sweeps breaks the
        registration), the sweep before the last such refusal (if that is later).
        """
        refused = [
            s
            for s in self._failed_registrations_s
            if self._tag_agreed_s < s <= self._disputed_from_s
        ]
        if not refused:
            return self._tag_agreed_s
        return max(self._failed_registrations_s[max(refused)], self._tag_agreed_s)

    def _settle_dispute(self, detection: TagDetection, view: _FrameView) -> None:
        """A sighting taken while the estimate doubts itself: how much doubt is left.

        Agreeing with the estimate (its offset within the 99.9 % region of
        :meth:`_sighting_cov_m2`) ends the doubt; otherwise the doubt is what it still
        disagrees by (the graph converging onto its tags over a few keyframes states the
        distance left, not the centimetres of its marginals).
        """
        offset, agrees = self._sighting_agrees(detection, view)
        if agrees:
            self._tag_doubt_var_m2 = 0.0
            self._tag_disputed = False
            self._disputed_from_s = np.inf
        else:
            self._tag_doubt_var_m2 = 0.5 * float(offset @ offset)

    def stated_covariance(self) -> np.ndarray:
        """:class:`LioSam`'s, plus the doubt gated sightings raise (:meth:`_dispute`)."""
        cov = super().stated_covariance()
        cov[0, 0] += self._tag_doubt_var_m2
        cov[1, 1] += self._tag_doubt_var_m2
        return cov

    def _gate_sigma_m(self) -> float:
        """The larger horizontal sigma the gate allows for.

        :class:`LioSam`'s stated one (the graph's marginals and the consider terms: a sweep
        the registration refused, the odometry's scale) and the tags' doubt only once
        several tags agree on it (:meth:`_dispute`; one tag may be a wrong survey id).
        """
        stated = super().stated_covariance()
        doubt = self._tag_doubt_var_m2 if self._tag_disputed else 0.0
        return float(np.sqrt(max(stated[0, 0], stated[1, 1]) + doubt))

    def _gate_px(self, range_m: np.ndarray, fx_px: float, sigma_m: float) -> np.ndarray:
        """The gate at ``range_m`` (:meth:`_gate_offset_px`), element-wise."""
        return np.maximum(self.tag_gate_px, 4.0 * fx_px * sigma_m / np.maximum(range_m, 0.1))

    def _gate_offset_px(
        self,
        corners_px: np.ndarray,
        corners_m: np.ndarray,
        viewer: gtsam.Pose3,
        calibration: gtsam.Cal3_S2,
        sigma_m: float,
    ) -> tuple[float, float]:
        """How far a sighting's corners lie from where the estimate expects them; the gate.

        The mean corner offset in pixels (infinite for a tag behind the camera) and the gate:
        ``tag_gate_px``, or four times the pixel offset the estimate's own horizontal sigma
        makes at the tag's range, whichever is larger. A robot decimetres off (and knowing
        it) still takes its tags; a tag with a wrong id (metres away, hundreds of pixels)
        never reaches the graph, where even a Huber kernel's small weight on it can leave the
        system too poorly conditioned to solve.
        """
        camera = gtsam.PinholeCameraCal3_S2(viewer, calibration)
        range_m = float(np.linalg.norm(viewer.transformTo(corners_m.mean(axis=0))))
        gate_px = float(self._gate_px(np.asarray(range_m), calibration.fx(), sigma_m))
        try:
            expected = np.array([camera.project(corner) for corner in corners_m])
        except RuntimeError:  # behind the camera
            return float("inf"), gate_px
        return float(np.mean(np.linalg.norm(expected - corners_px, axis=1))), gate_px

    def _on_graph_restart(self) -> None:
        """The new graph has no tag landmarks, and no keyframe a pending sighting is on."""
        self._take_detected()
        self._landmarks = set()
        self._mounts = set()
        self._pending = []
        self._pending_tags = set()

    def _extra_factors(
        self, j: int, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values
    ) -> None:
        self._take_detected()
        if self._pending and self._tag_disputed and not self._cut_for_dispute:
            # The first sightings a dispute lets through: the robot was moved, so the graph
            # is cut where it was (as for disputed RTK fixes, :meth:`LioSam._cut_chain`).
            self._cut_after_s = self._moved_after_s()
            self._cut_for_dispute = True
        for sighting in self._pending:
            tag_id = sighting.tag_id
            if tag_id not in self._landmarks:
                pose = self._tag_pose[tag_id]
                graph.add(gtsam.PriorFactorPose3(_tag_key(tag_id), pose, self._tag_prior))
                values.insert(_tag_key(tag_id), pose)
                self._landmarks.add(tag_id)
            mount = self._mount_index.setdefault(
                sighting.mount.matrix().tobytes(), len(self._mount_index)
            )
            if mount not in self._mounts:
                key = _mount_key(mount)
                graph.add(gtsam.PriorFactorPose3(key, sighting.mount, self._mount_prior))
                values.insert(key, sighting.mount)
                self._mounts.add(mount)
            graph.add(
                sighting_factor(
                    X(sighting.keyframe),
                    _mount_key(mount),
                    _tag_key(tag_id),
                    sighting.motion,
                    sighting.corners_px,
                    self._corners_in_tag_m,
                    sighting.calibration,
                    sighting_noise(sighting.sd_px, self.shared_pixel_sd_px, self.tag_huber_px),
                )
            )
            self.tag_factors += 1
            self._last_tag_factor_s = self.stamp_s
            # A surveyed tag places the robot as a fix does: the stated consider terms count
            # from the sighting's keyframe (without this the odometry-scale term grew with
            # all the distance driven on tags, 0.95 m stated after 36 m while 0.1 m off),
            # and a sweep refused before its frame is settled (not one refused after it: a
            # frame detected meanwhile can be older than a kidnap).
            since_m = self._travel_m[j] - self._travel_m[sighting.keyframe]
            self._travel_since_fix_m = min(self._travel_since_fix_m, since_m)
            if all(s < sighting.stamp_s for s in self._failed_registrations_s):
                self._gap_var_m2 = 0.0
        self._pending = []
        self._pending_tags = set()


class AprilLioSamGnss(AprilLioSam):
    """:class:`AprilLioSam` with :class:`LioSamGnss`'s GNSS factors."""

    name = "april_lio_sam_gnss"
    use_gnss = True
