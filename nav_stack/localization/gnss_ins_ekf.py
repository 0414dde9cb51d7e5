"""GNSS/INS error-state Kalman filter: IMU strapdown, wheel odometry, RTK fixes.

The multi-mode satellite/sensor navigation of the INS study. The nominal state is position,
velocity and attitude of base_link in the map frame (world ENU) with accelerometer and
gyroscope biases; a 15-dimensional error state (position, velocity, attitude about the body
axes, the two biases) carries the covariance (Solà, "Quaternion kinematics for the
error-state Kalman filter", 2017, local-angle form).

- **Prediction** with every IMU sample (200 Hz): strapdown integration of specific force and
  angular rate, less the estimated biases.
- **Wheel odometry**: the encoders' mean wheel speed is the forward body velocity; a ground
  robot does not slide sideways or take off, so lateral and vertical body velocity are
  measured as zero (the non-holonomic constraint). At rest this also holds the biases still.
- **GNSS**: each fix, converted from latitude/longitude to the map frame, measures the
  antenna's position (lever arm applied) with the receiver's reported sigma, brought forward
  by the estimated velocity over the fix's age. Fixes that fail a chi-square gate on the
  innovation (which allows for the consider terms below) are rejected (wrong fixes near
  trees); many consecutive rejections mean the filter itself drifted, and the next fix is
  taken with the position covariance reopened.
- **Alignment**: before it moves the robot stands still for ``alignment_s``: the mean
  specific force gives roll and pitch, the magnetometer (tilt-compensated, against the site's
  field) gives yaw, the mean angular rate the gyro bias; the first fix gives position.
  Still wheels are not enough: the IMU must say the body kept still too (a robot set down
  rocks on its tyres, and the rocking taken for gyro bias tilts the attitude by degrees).
  A robot that is already moving when the filter starts (a replay joined late, an episode
  that starts driving) aligns from the GNSS track instead: two accepted fixes at least
  ``motion_alignment_m`` apart within ``motion_alignment_window_s``, driven nearly straight
  (the gyro's integrated turn under 3 degrees), give the heading (the track's bearing,
  reversed when the wheels turn backwards) and the velocity; the mean specific force over
  the same span gives roll and pitch (a forward acceleration a tilts them by a / g: the
  covariance says 1 degree), and the gyro bias starts at zero with the datasheet's zero-rate
  uncertainty ``gyro_bias_sd``, for the GNSS and wheel updates to estimate.

**The covariance an estimate states** is the filter's, plus what the filter leaves out: a
fixed solution's error is mostly time-correlated (multipath and residual atmosphere decay
over minutes), so ten fixes a second do not average it down as the filter's white-noise
model assumes, and receivers report an SD smaller than their error, by a factor that
depends on the solution and grows as the canopy takes the sky (the robot's receiver
calibration, :mod:`orchard_sim.sensors.gnss_calibration`, :func:`believed_gnss_sd_m`:
``gnss_sigma_scale`` and ``gnss_excess_scale`` for RTK fixed fixes, their ``gnss_float_*``
and ``gnss_single_*`` twins). The stated position covariance adds, per axis,
``gnss_correlated_fraction * believed^2`` of the last accepted fix,
plus what worse fixes before it left in the estimate (a "consider"
term: the estimate itself is the filter's; :meth:`GnssInsEkf._carry_correlated`) and the
antenna lever arm's calibration uncertainty ``lever_arm_sd_m``, and, since the last accepted
fix, ``odometry_scale_sd`` of the distance driven (a wheel's radius and its load deflection
are a scale error, which the filter's white wheel-speed noise does not grow like). Without
them the filter claimed 3 mm while 2-5 cm off under field realism (NEES 80).

**Integrity**: a fix of quality NONE (the receiver has no solution) ends the GNSS modes at
once; while the latest fix is refused by the gate, the stated covariance also covers the
horizontal disagreement with it (the filter cannot tell a wrong fix from a robot that was
moved: it says how far off it may be), and when it reopens to take such fixes the same
disagreement stays stated, fading over ``reopen_doubt_s`` of RTK fixed fixes (float and
standalone fixes share their error, so their agreement proves nothing); an accelerometer
sample more than ``accel_spike_mps2`` from the mean of the last ``spike_window_s`` (a knock,
a loose connector: nothing the Scout's drive can do) is replaced by that mean, and the
velocity's covariance takes the velocity it could have carried; a gyro sample more than
``gyro_spike_radps`` from its mean likewise, the attitude's covariance taking the turn.
Messages that repeat their stream's last reading bit for bit (a frozen driver:
:mod:`nav_stack.localization.frozen`) are dropped; without IMU samples for ``imu_timeout_s``
the filter is ``lost``, and when they return the position's covariance takes the distance
the robot could have driven meanwhile.

Modes: ``rtk`` (a fixed solution accepted within ``gnss_timeout_s``, and no fix refused
since), ``gnss`` (the same of a float, DGPS or single solution), ``dead_reckoning`` (no fix
accepted lately, or the latest refused: IMU and wheels carry the estimate while its
horizontal sigma stays under ``lost_sigma_m``), ``lost`` (not aligned yet, no fix ever, the
sigma grew past ``lost_sigma_m``, or no IMU sample for ``imu_timeout_s``).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from nav_stack.geometry import (
    geodetic_to_enu,
    quat_from_euler,
    quat_from_rotvec,
    quat_multiply,
    quat_to_matrix,
    skew,
)
from nav_stack.localization.frozen import FrozenStreams
from nav_stack.messages import (
    FixQuality,
    GnssFix,
    ImuSample,
    NavContext,
    PoseEstimate,
    WheelOdometry,
)
from nav_stack.odometry import forward_speed_mps
from nav_stack.params import require_positive

GATE_CHI2_3DOF = 16.27
"""99.9 % quantile of chi-square with 3 degrees of freedom."""

GATE_CHI2_2DOF = 13.82
"""99.9 % quantile of chi-square with 2 degrees of freedom."""

GATE_CHI2_1DOF = 10.83
"""99.9 % quantile of chi-square with 1 degree of freedom."""

# This robot's receiver calibration: the pooled rows of scenarios/calibration/gnss_receiver.csv
# (``make calibrate-gnss``: ten 20-minute sessions against a reference at two sites, the
# default canopy and a dense one, 2026-12-24), the factors rounded to 0.1, the excesses to
# 0.01. By session (RTK fixed): scale 1.60-2.91, excess scale 0-5.1 (one session's excess
# range is too narrow to fit it; pooled, the two sites' fixes fit it).
FIXED_SIGMA_SCALE = 2.2
"""An RTK fixed fix's true SD over its reported one under an open sky (wrong fixes left to
the gate)."""

FIXED_EXCESS_SCALE = 5.5
"""How fast that factor grows (in quadrature) with the reported SD's excess over
:data:`FIXED_OPEN_SD_M` (:func:`believed_gnss_sd_m`): the canopy's multipath."""

FIXED_OPEN_SD_M = 0.0075
"""The smallest horizontal SD the receiver reports for an RTK fixed fix (an open sky)."""

FIXED_MAX_EXCESS = 0.57
"""The largest excess the calibration saw (the factor is held there beyond it)."""

FLOAT_SIGMA_SCALE = 2.1
"""The factor of an RTK float fix."""

FLOAT_EXCESS_SCALE = 0.0
"""Its growth with the excess (none was measured: the float's wander swamps multipath)."""

FLOAT_OPEN_SD_M = 0.15
"""The smallest horizontal SD the receiver reports for an RTK float fix."""

FLOAT_MAX_EXCESS = 0.83
"""The largest excess the calibration saw at RTK float."""

SINGLE_SIGMA_SCALE = 1.8
"""The factor of a standalone (or DGPS) fix."""

SINGLE_EXCESS_SCALE = 2.1
"""Its growth with the excess (reflections off trunks under the canopy)."""

SINGLE_OPEN_SD_M = 1.0
"""The smallest horizontal SD the receiver reports for a standalone fix."""

SINGLE_MAX_EXCESS = 0.5
"""The largest excess the calibration saw standalone."""


def believed_gnss_sd_m(
    reported_sd_m: np.ndarray,
    scale: float,
    excess_scale: float,
    open_sd_m: float,
    max_excess: float = np.inf,
) -> np.ndarray:
    """(..., 3) the SD of fixes that reported ``reported_sd_m`` (..., 3), as calibrated.

    ``reported * sqrt(scale^2 + (excess_scale * excess)^2)``, the excess
    ``reported_h / open_sd_m - 1`` (``reported_h`` the larger of the two horizontal SDs)
    within ``0..max_excess``, the range the calibration saw: the fit of
    ``orchard_sim.sensors.gnss_calibration``.
    """
    reported = np.asarray(reported_sd_m, dtype=float)
    horizontal = np.max(reported[..., :2], axis=-1, keepdims=True)
    excess = np.clip(horizontal / open_sd_m - 1.0, 0.0, max_excess)
    return reported * np.sqrt(scale**2 + (excess_scale * excess) ** 2)


STANDSTILL_SPEED_MPS = 0.02
"""Wheel speeds under this count as standing still (for the alignment)."""

_P, _V, _TH, _BA, _BG = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)


def _tilt_from_specific_force(f_mps2: np.ndarray) -> tuple[float, float]:
    """Roll and pitch of a body whose mean specific force is ``f_mps2`` (gravity's reaction)."""
    roll = float(np.arctan2(f_mps2[1], f_mps2[2]))
    pitch = float(np.arctan2(-f_mps2[0], np.hypot(f_mps2[1], f_mps2[2])))
    return roll, pitch


class GnssInsEkf:
    """Error-state EKF over IMU, wheel odometry and GNSS (see the module docstring).

    Noise defaults are the datasheet figures of a consumer MEMS IMU (TDK ICM-20948) and of
    an RTK receiver, as an engineer would configure the filter for the Scout's sensors.

    Args:
        context: Lever arms, geodetic origin, the site's magnetic field.
        accel_noise_density: Accelerometer white noise, m/s²/√Hz.
        gyro_noise_density: Gyroscope white noise, rad/s/√Hz.
        accel_bias_random_walk: m/s³/√Hz.
        gyro_bias_random_walk: rad/s²/√Hz.
        gyro_scale_uncertainty: Relative scale-factor error of the gyro, added as process
            noise proportional to the turn rate (the filter does not estimate scale).
        accel_bias_sd: Initial accelerometer bias uncertainty, m/s².
        wheel_speed_sd_mps: Noise of the forward speed from the encoders.
        wheel_slip_per_radps: Extra forward-speed sigma per rad/s of turn rate (skid).
        nonholonomic_sd_mps: Sigma of the zero lateral / vertical body velocity.
        gnss_sigma_floor_m: Smallest sigma taken for a fix.
        gnss_timeout_s: A fix accepted within this time sets the mode.
        max_consecutive_rejections: After this many rejected fixes in a row, the next is taken.
        lost_sigma_m: Horizontal position sigma beyond which the filter reports ``lost``.
        alignment_s: Standstill time used for the initial alignment.
        standstill_spread: The alignment's standstill: the IMU's readings scatter at most this
            many times the datasheet's noise per sample.
        standstill_sigmas: ... and the means of its two halves agree within this many sigmas
            of the noise (None: the IMU is not checked, the wheels alone say standstill).
        motion_alignment_m: Track length an alignment in motion needs.
        motion_alignment_window_s: The track's fixes must lie within this time.
        gyro_bias_sd: Initial gyro bias uncertainty when aligning in motion, rad/s (the
            ICM-20948's ±5 deg/s zero-rate tolerance taken as 2 sigma).
        gnss_sigma_scale: An RTK fixed fix's true SD over the SD it reports under an open
            sky (receivers are optimistic), for the stated covariance: this robot's
            receiver calibration (:func:`orchard_sim.sensors.gnss_calibration.
            calibrate_receiver`: the receiver carried through two calibration orchards
            against a reference).
        gnss_excess_scale: How fast that factor grows (in quadrature) with the excess of
            the reported horizontal SD over ``gnss_open_sd_m`` (:func:`believed_gnss_sd_m`).
        gnss_open_sd_m: The smallest horizontal SD the receiver reports for a fixed fix.
        gnss_max_excess: The largest excess the calibration saw: beyond it the factor holds.
        gnss_float_sigma_scale: ``gnss_sigma_scale`` of an RTK float fix (and below, the
            ``gnss_float_*`` and ``gnss_single_*`` twins of the others).
        gnss_single_sigma_scale: The same of a standalone (or DGPS) fix.
        gnss_correlated_fraction: Share of a fix's error variance that is correlated over
            minutes, for the stated covariance.
        lever_arm_sd_m: SD per axis of the antenna lever arm's calibration.
        odometry_scale_sd: Relative scale uncertainty of the odometry (tyre radius and
            deflection: 1-2 % for pneumatic tyres), for the stated covariance.
        reopen_doubt_s: After the filter reopened its position to take a fix it had refused
            ``max_consecutive_rejections`` times, the disagreement stays in the stated
            covariance, fading to nothing over this time of RTK fixed fixes (a receiver keeps
            a wrong integer fix for seconds; the filter cannot tell that from having been
            moved); while it takes float or standalone fixes the doubt does not fade.
        gate_allows_consider: The fix gate allows for the consider terms (False: the gate of
            before, on the filter's covariance alone).
        accel_spike_mps2: An accelerometer sample this far from the recent mean is a spike.
        gyro_spike_radps: A gyro sample this far from the recent mean is a spike (the
            Scout's yaw rate changes by far less within ``spike_window_s``; a bump's roll and
            pitch rates stay under 0.5 rad/s).
        spike_window_s: Time constant of the means.
        imu_timeout_s: Without an IMU sample for this long (none, or frozen repeats: see
            :mod:`nav_stack.localization.frozen`) while other messages come, the filter is
            ``lost``.
        rtk_wait_s: How long after the first fix the filter waits for an RTK-fixed one to
            align on (an operator waits for the fixed light before driving off); after it, any
            fix will do.
        wheel_gate_mps: A forward speed from the encoders more than this from the filter's,
            and outside the 99.9 % region of its innovation, is not taken (None: all are, as
            before issue 17). Not the innovation test alone: under field realism the wheels'
            speed scatters by 0.04 m/s at 1 m/s (the physics' wheel bounce on rough ground)
            against ``wheel_speed_sd_mps``, and that test refused 5-9 % of clean readings.
        drop_repeated_readings: Drop messages that repeat their stream's last reading bit
            for bit (a frozen driver; :mod:`nav_stack.localization.frozen`). Real sensors'
            noise makes two readings differ; for noise-free synthetic streams pass False.
        gravity_mps2: Local gravity.
    """

    name = "gnss_ins_ekf"
    uses_ground_truth = False

    def __init__(
        self,
        context: NavContext,
        accel_noise_density: float = 2.3e-3,
        gyro_noise_density: float = 2.6e-4,
        accel_bias_random_walk: float = 4.0e-4,
        gyro_bias_random_walk: float = 3.0e-5,
        gyro_scale_uncertainty: float = 0.015,
        accel_bias_sd: float = 0.05,
        wheel_speed_sd_mps: float = 0.02,
        wheel_slip_per_radps: float = 0.1,
        nonholonomic_sd_mps: float = 0.03,
        gnss_sigma_floor_m: float = 0.01,
        gnss_timeout_s: float = 0.5,
        max_consecutive_rejections: int = 10,
        lost_sigma_m: float = 1.0,
        alignment_s: float = 1.0,
        standstill_spread: float = 3.0,
        standstill_sigmas: float | None = 5.0,
        motion_alignment_m: float = 1.0,
        motion_alignment_window_s: float = 3.0,
        gyro_bias_sd: float = 0.0436,
        rtk_wait_s: float = 60.0,
        gnss_sigma_scale: float = FIXED_SIGMA_SCALE,
        gnss_float_sigma_scale: float = FLOAT_SIGMA_SCALE,
        gnss_single_sigma_scale: float = SINGLE_SIGMA_SCALE,
        gnss_excess_scale: float = FIXED_EXCESS_SCALE,
        gnss_float_excess_scale: float = FLOAT_EXCESS_SCALE,
        gnss_single_excess_scale: float = SINGLE_EXCESS_SCALE,
        gnss_open_sd_m: float = FIXED_OPEN_SD_M,
        gnss_float_open_sd_m: float = FLOAT_OPEN_SD_M,
        gnss_single_open_sd_m: float = SINGLE_OPEN_SD_M,
        gnss_max_excess: float = FIXED_MAX_EXCESS,
        gnss_float_max_excess: float = FLOAT_MAX_EXCESS,
        gnss_single_max_excess: float = SINGLE_MAX_EXCESS,
        gnss_correlated_fraction: float = 0.8,
        lever_arm_sd_m: float = 0.01,
        odometry_scale_sd: float = 0.02,
        reopen_doubt_s: float = 10.0,
        gate_allows_consider: bool = True,
        accel_spike_mps2: float = 10.0,
        gyro_spike_radps: float = 1.5,
        spike_window_s: float = 0.05,
        imu_timeout_s: float = 0.1,
        wheel_gate_mps: float | None = 0.2,
        drop_repeated_readings: bool = True,
        gravity_mps2: float = 9.81,
    ) -> None:
        require_positive(
            accel_noise_density=accel_noise_density,
            gyro_noise_density=gyro_noise_density,
            wheel_speed_sd_mps=wheel_speed_sd_mps,
            nonholonomic_sd_mps=nonholonomic_sd_mps,
            gnss_sigma_floor_m=gnss_sigma_floor_m,
            gnss_timeout_s=gnss_timeout_s,
            lost_sigma_m=lost_sigma_m,
            alignment_s=alignment_s,
            standstill_spread=standstill_spread,
            motion_alignment_m=motion_alignment_m,
            motion_alignment_window_s=motion_alignment_window_s,
            gyro_bias_sd=gyro_bias_sd,
            gnss_sigma_scale=gnss_sigma_scale,
            gnss_float_sigma_scale=gnss_float_sigma_scale,
            gnss_single_sigma_scale=gnss_single_sigma_scale,
            gnss_open_sd_m=gnss_open_sd_m,
            gnss_float_open_sd_m=gnss_float_open_sd_m,
            gnss_single_open_sd_m=gnss_single_open_sd_m,
            accel_spike_mps2=accel_spike_mps2,
            gyro_spike_radps=gyro_spike_radps,
            spike_window_s=spike_window_s,
            reopen_doubt_s=reopen_doubt_s,
            imu_timeout_s=imu_timeout_s,
            gravity_mps2=gravity_mps2,
        )
        if standstill_sigmas is not None:
            require_positive(standstill_sigmas=standstill_sigmas)
        if not 0.0 <= gnss_correlated_fraction <= 1.0:
            raise ValueError(
                f"gnss_correlated_fraction must be within 0..1, got {gnss_correlated_fraction}"
            )
        for name, value in (
            ("lever_arm_sd_m", lever_arm_sd_m),
            ("odometry_scale_sd", odometry_scale_sd),
            ("gnss_excess_scale", gnss_excess_scale),
            ("gnss_float_excess_scale", gnss_float_excess_scale),
            ("gnss_single_excess_scale", gnss_single_excess_scale),
            ("gnss_max_excess", gnss_max_excess),
            ("gnss_float_max_excess", gnss_float_max_excess),
            ("gnss_single_max_excess", gnss_single_max_excess),
        ):
            if not value >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {value}")
        self.context = context
        self.accel_noise_density = accel_noise_density
        self.gyro_noise_density = gyro_noise_density
        self.accel_bias_random_walk = accel_bias_random_walk
        self.gyro_bias_random_walk = gyro_bias_random_walk
        self.gyro_scale_uncertainty = gyro_scale_uncertainty
        self.accel_bias_sd = accel_bias_sd
        self.wheel_speed_sd_mps = wheel_speed_sd_mps
        self.wheel_slip_per_radps = wheel_slip_per_radps
        self.nonholonomic_sd_mps = nonholonomic_sd_mps
        self.gnss_sigma_floor_m = gnss_sigma_floor_m
        self.gnss_timeout_s = gnss_timeout_s
        self.max_consecutive_rejections = max_consecutive_rejections
        self.lost_sigma_m = lost_sigma_m
        self.alignment_s = alignment_s
        self.standstill_spread = standstill_spread
        self.standstill_sigmas = standstill_sigmas
        self.motion_alignment_m = motion_alignment_m
        self.motion_alignment_window_s = motion_alignment_window_s
        self.gyro_bias_sd = gyro_bias_sd
        self.rtk_wait_s = rtk_wait_s
        # The receiver calibration by fix quality (believed_gnss_sd_m's arguments after the
        # reported SD); DGPS fixes and any other quality are believed as standalone ones.
        self._gnss_belief: dict[int, tuple[float, float, float, float]] = {
            FixQuality.RTK_FIXED: (
                gnss_sigma_scale,
                gnss_excess_scale,
                gnss_open_sd_m,
                gnss_max_excess,
            ),
            FixQuality.RTK_FLOAT: (
                gnss_float_sigma_scale,
                gnss_float_excess_scale,
                gnss_float_open_sd_m,
                gnss_float_max_excess,
            ),
        }
        self._gnss_single_belief = (
            gnss_single_sigma_scale,
            gnss_single_excess_scale,
            gnss_single_open_sd_m,
            gnss_single_max_excess,
        )
        self.gnss_correlated_fraction = gnss_correlated_fraction
        self.lever_arm_sd_m = lever_arm_sd_m
        self.odometry_scale_sd = odometry_scale_sd
        self.reopen_doubt_s = reopen_doubt_s
        self.gate_allows_consider = gate_allows_consider
        self.accel_spike_mps2 = accel_spike_mps2
        self.gyro_spike_radps = gyro_spike_radps
        self.spike_window_s = spike_window_s
        self.imu_timeout_s = imu_timeout_s
        self.wheel_gate_mps = wheel_gate_mps
        self.drop_repeated_readings = drop_repeated_readings
        self.gravity = np.array([0.0, 0.0, -gravity_mps2])
        self.lever_arm_m = np.asarray(context.gnss_antenna.translation_m, dtype=float)
        self.field_enu = np.asarray(context.magnetic_field_enu_t, dtype=float)
        self.reset()

    # ---------------------------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the unaligned state."""
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.ba = np.zeros(3)
        self.bg = np.zeros(3)
        self.P = np.eye(15)
        self.aligned = False
        self.stamp_s = -np.inf
        self.gyro_radps = np.zeros(3)
        self.accel_mps2 = np.zeros(3)
        self._static: deque[ImuSample] = deque()
        self._recent_imu: deque[ImuSample] = deque()
        self._track: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._wheel_speed_mps = 0.0
        self._first_imu_s: float | None = None
        self._last_wheels: WheelOdometry | None = None
        self._moving = False
        self._last_fix_accepted_s = -np.inf
        self._last_fix_quality = FixQuality.NONE
        self._rejections = 0
        self._first_fix_s: float | None = None
        self._fix_sd_m = np.zeros(3)  # believed, of the last accepted fix (or the aligning one)
        self._carried_var_m2 = np.zeros(3)  # earlier, worse fixes' error still in the estimate
        self._travel_since_fix_m = 0.0
        self._gap_var_m2 = 0.0  # where the robot may have driven while the IMU was silent
        self._disputed_var_m2 = 0.0  # half the squared disagreement with a refused fix
        self._doubt_var_m2 = 0.0  # the same with the fix a reopening took
        self._doubt_from_s = -np.inf
        self._mean_force_mps2: np.ndarray | None = None
        self._mean_rate_radps: np.ndarray | None = None
        self._frozen = FrozenStreams()
        self.last_was_repeat = False
        """Whether the latest message was a frozen repeat (and dropped)."""
        self._latest_stamp_s = -np.inf  # of any message, repeats too: the robot's "now"
        self.imu_spikes = 0
        self.wheel_speeds_refused = 0
        self.accepted_fixes = 0
        self.rejected_fixes = 0

    def update(self, message: Any) -> None:
        """Take one message; older than the filter's time, or a frozen repeat: dropped."""
        stamp_s = getattr(message, "stamp_s", None)
        if stamp_s is not None and np.isfinite(stamp_s):
            self._latest_stamp_s = max(self._latest_stamp_s, float(stamp_s))
        self.last_was_repeat = self.drop_repeated_readings and self._frozen.is_repeat(message)
        if self.last_was_repeat:
            return
        self._route(message)

    def _route(self, message: Any) -> None:
        """Hand a message to its handler (subclasses add theirs)."""
        if isinstance(message, ImuSample):
            self._on_imu(message)
        elif isinstance(message, WheelOdometry):
            self._on_wheels(message)
        elif isinstance(message, GnssFix):
            self._on_gnss(message)

    def estimate(self) -> PoseEstimate | None:
        """The current estimate, or None before alignment."""
        if not self.aligned:
            return None
        return PoseEstimate(
            # Without IMU samples the filter's time stands still; it is lost now.
            float(self._latest_stamp_s if self.imu_silent else self.stamp_s),
            self.p.copy(),
            self.q.copy(),
            self.stated_covariance(),
            self.mode,
            self.v.copy(),
        )

    def stated_covariance(self) -> np.ndarray:
        """(6, 6) over x, y, z, roll, pitch, yaw: the filter's, plus the consider terms.

        The module docstring says what is added to the position block and why.
        """
        cov = np.zeros((6, 6))
        cov[:3, :3] = self.P[_P, _P]
        cov[3:, 3:] = self.P[_TH, _TH]
        cov[:3, 3:] = self.P[_P, _TH]
        cov[3:, :3] = self.P[_TH, _P]
        cov[np.diag_indices(3)] += self._model_error_var_m2()
        disputed = self._disputed_var_m2 + self._doubt_now_m2()
        cov[0, 0] += disputed
        cov[1, 1] += disputed
        return cov

    def _model_error_var_m2(self) -> np.ndarray:
        """(3,) position variance the filter's white-noise model leaves out, per axis.

        The fixes' correlated error (scaled for the receiver's optimism), the lever arm's
        calibration, and (horizontally) the odometry's scale error since the last fix.
        """
        correlated = self._correlated_var_m2(self._fix_sd_m) + self._carried_var_m2
        scale = (self.odometry_scale_sd * self._travel_since_fix_m) ** 2 + self._gap_var_m2
        return correlated + self.lever_arm_sd_m**2 + np.array([scale, scale, 0.0])

    def believed_sd_m(self, quality: int, reported_sd_m: np.ndarray) -> np.ndarray:
        """(3,) a fix's SD as the receiver calibration says it is.

        :func:`believed_gnss_sd_m` of the SD the fix reported (as reported, not floored)
        with its quality's calibration, floored at ``gnss_sigma_floor_m``.
        """
        fit = self._gnss_belief.get(quality, self._gnss_single_belief)
        return np.maximum(believed_gnss_sd_m(reported_sd_m, *fit), self.gnss_sigma_floor_m)

    def _correlated_var_m2(self, sd_m: np.ndarray) -> np.ndarray:
        """(3,) the correlated share of the error of fixes whose believed SD is ``sd_m``."""
        return self.gnss_correlated_fraction * sd_m**2

    def _carry_correlated(self, variance_before_m2: np.ndarray, sd_m: np.ndarray) -> None:
        """After a fix is taken: how much of worse fixes' correlated error the estimate holds.

        The estimate followed fixes whose error is correlated over minutes; when better
        fixes come (RTK fixed after float, after an outage), the filter, which took that
        error for white noise it had averaged away, moves only by its gain (a tenth of a
        0.25 m float error at the first fixed fix), so the error stays while the new fixes'
        reported SD says a centimetre (the stated SD fell to 2 cm at once). Consider
        analysis: a bias the filter does not estimate is left in the estimate by ``1 - k``
        at each update, ``k`` the position gain (``1 - k`` = the position variance after the
        update over the one before, per axis). So when a fix's believed SD is under half
        that of the one before (a better solution, not the reported SD's own wander), what the
        earlier fixes' correlated variance exceeds the new fix's by is carried, and it
        shrinks by ``(1 - k)^2`` at every fix taken.
        """
        kept = np.minimum((np.diag(self.P)[_P] / np.maximum(variance_before_m2, 1e-30)) ** 2, 1.0)
        carried = self._carried_var_m2
        if np.max(sd_m[:2]) < 0.5 * np.max(self._fix_sd_m[:2]):
            earlier = self._correlated_var_m2(self._fix_sd_m) + carried
            carried = np.maximum(earlier - self._correlated_var_m2(sd_m), 0.0)
        self._carried_var_m2 = kept * carried

    def _doubt_now_m2(self) -> float:
        """What is left of a reopening's doubt (fading over ``reopen_doubt_s``)."""
        fade = 1.0 - (self.stamp_s - self._doubt_from_s) / self.reopen_doubt_s
        return self._doubt_var_m2 * max(fade, 0.0)

    @property
    def mode(self) -> str:
        """``rtk``, ``gnss``, ``dead_reckoning`` or ``lost`` (module docstring)."""
        if not self.aligned or self.imu_silent:
            return "lost"
        recent = self.stamp_s - self._last_fix_accepted_s <= self.gnss_timeout_s
        if recent and self._rejections == 0:
            return "rtk" if self._last_fix_quality == FixQuality.RTK_FIXED else "gnss"
        horizontal_sigma = float(np.sqrt(max(self.P[0, 0], self.P[1, 1])))
        return "dead_reckoning" if horizontal_sigma <= self.lost_sigma_m else "lost"

    @property
    def latest_stamp_s(self) -> float:
        """The stamp of the latest message of any kind (frozen repeats too): the robot's now."""
        return self._latest_stamp_s

    @property
    def imu_silent(self) -> bool:
        """No IMU sample (none, or only frozen repeats) for ``imu_timeout_s`` while others come.

        The filter's time is the IMU's: without it nothing is propagated and the estimate
        stands still, so it says ``lost`` (and the controller stops) until samples return.
        """
        return self.aligned and self._latest_stamp_s - self.stamp_s > self.imu_timeout_s

    # ---------------------------------------------------------------------------------------
    # IMU: alignment, then strapdown prediction
    # ---------------------------------------------------------------------------------------

    def _on_imu(self, sample: ImuSample) -> None:
        if sample.stamp_s <= self.stamp_s:
            return
        f = np.asarray(sample.specific_force_mps2, dtype=float)
        w = np.asarray(sample.angular_velocity_radps, dtype=float)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(w))):
            return
        if not self.aligned:
            self.stamp_s = sample.stamp_s
            if self._first_imu_s is None:
                self._first_imu_s = sample.stamp_s
            if self._moving:  # Alignment needs a standstill: start the window again.
                self._static.clear()
            self._static.append(sample)
            while self._static and self._static[0].stamp_s < sample.stamp_s - self.alignment_s:
                self._static.popleft()
            self._recent_imu.append(sample)
            oldest = sample.stamp_s - self.motion_alignment_window_s - 0.5
            while self._recent_imu and self._recent_imu[0].stamp_s < oldest:
                self._recent_imu.popleft()
            return
        gap_s = sample.stamp_s - self.stamp_s
        dt = min(gap_s, 0.1)
        if gap_s > self.imu_timeout_s:
            # Samples return after a gap: the motion meanwhile was not integrated. The robot
            # moved at most at its top speed; the velocity is known no better than itself.
            speed = float(np.linalg.norm(self.v))
            unseen_m = self.context.max_speed_mps * (gap_s - dt)
            self.P[_P, _P] += np.eye(3) * unseen_m**2
            self.P[_V, _V] += np.eye(3) * max(speed, 0.1) ** 2
            # Stated until a fix is taken (a subclass whose P is not the filter's, the
            # factor graph's marginals, would forget it otherwise).
            self._gap_var_m2 += unseen_m**2
        self.stamp_s = sample.stamp_s
        f, w = self._despiked(f, w, dt)
        self.gyro_radps, self.accel_mps2 = w, f
        self._predict(f - self.ba, w - self.bg, dt)
        self._travel_since_fix_m += float(np.hypot(self.v[0], self.v[1])) * dt

    def _despiked(self, f: np.ndarray, w: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``f`` and ``w``, each replaced by its recent mean if it is a spike.

        Module docstring, Integrity. A replaced sample leaves the velocity (accelerometer)
        or the attitude (gyro) the uncertainty of what it could have carried.
        """
        if self._mean_force_mps2 is None or self._mean_rate_radps is None:
            self._mean_force_mps2, self._mean_rate_radps = f.copy(), w.copy()
            return f, w
        alpha = min(dt / self.spike_window_s, 1.0)
        f = self._despike(f, self._mean_force_mps2, self.accel_spike_mps2, _V, alpha, dt)
        w = self._despike(w, self._mean_rate_radps, self.gyro_spike_radps, _TH, alpha, dt)
        return f, w

    def _despike(
        self,
        value: np.ndarray,
        mean: np.ndarray,
        threshold: float,
        block: slice,
        alpha: float,
        dt: float,
    ) -> np.ndarray:
        """``value``, or ``mean`` (updated in place otherwise) if it jumped past ``threshold``.

        A replaced sample adds what it could have carried over ``dt`` to the ``block`` of P.
        """
        jump = float(np.linalg.norm(value - mean))
        if jump > threshold:
            self.imu_spikes += 1
            self.P[block, block] += np.eye(3) * (jump * dt) ** 2
            return mean.copy()
        mean += alpha * (value - mean)
        return value

    def _predict(self, f_b: np.ndarray, w_b: np.ndarray, dt: float) -> None:
        R = quat_to_matrix(self.q)
        a_w = R @ f_b + self.gravity
        self.p = self.p + self.v * dt + 0.5 * a_w * dt * dt
        self.v = self.v + a_w * dt
        self.q = quat_multiply(self.q, quat_from_rotvec(w_b * dt))
        self.q /= np.linalg.norm(self.q)

        Phi = np.eye(15)
        Phi[_P, _V] = np.eye(3) * dt
        Phi[_V, _TH] = -R @ skew(f_b) * dt
        Phi[_V, _BA] = -R * dt
        Phi[_TH, _TH] = np.eye(3) - skew(w_b) * dt
        Phi[_TH, _BG] = -np.eye(3) * dt
        gyro_var = self.gyro_noise_density**2 + (self.gyro_scale_uncertainty * np.abs(w_b)) ** 2
        Q = np.zeros(15)
        Q[_V] = self.accel_noise_density**2 * dt
        Q[_TH] = gyro_var * dt
        Q[_BA] = self.accel_bias_random_walk**2 * dt
        Q[_BG] = self.gyro_bias_random_walk**2 * dt
        self.P = Phi @ self.P @ Phi.T
        self.P[np.diag_indices(15)] += Q

    def _align(self, fix_enu: np.ndarray, sigma: np.ndarray) -> bool:
        """Initial attitude, gyro bias and position; False if the standstill is too short."""
        if self._first_imu_s is None or len(self._static) < 2:
            return False
        span = self._static[-1].stamp_s - self._static[0].stamp_s
        if span < 0.9 * self.alignment_s or self._moving or not self._imu_at_rest():
            return False
        f = np.mean([s.specific_force_mps2 for s in self._static], axis=0)
        w = np.mean([s.angular_velocity_radps for s in self._static], axis=0)
        m = np.mean([s.magnetic_field_t for s in self._static], axis=0)
        roll, pitch = _tilt_from_specific_force(f)
        # Level the magnetometer reading, then compare its bearing with the site's field.
        level = quat_to_matrix(quat_from_euler(roll, pitch, 0.0)) @ m
        field_bearing = np.arctan2(self.field_enu[1], self.field_enu[0])
        yaw = float(field_bearing - np.arctan2(level[1], level[0]))
        self.q = quat_from_euler(roll, pitch, yaw)
        self.bg = w
        self.ba = np.zeros(3)
        self.v = np.zeros(3)
        self.p = fix_enu - quat_to_matrix(self.q) @ self.lever_arm_m
        self.P = np.diag(
            [
                *(np.maximum(sigma, self.gnss_sigma_floor_m) ** 2),
                *([0.01**2] * 3),
                *([np.radians(0.5) ** 2] * 2),
                np.radians(3.0) ** 2,
                *([self.accel_bias_sd**2] * 3),
                *([(self.gyro_noise_density / np.sqrt(span)) ** 2 + 1e-8] * 3),
            ]
        )
        self.stamp_s = self._static[-1].stamp_s
        self.aligned = True
        self._fix_sd_m = np.maximum(sigma, self.gnss_sigma_floor_m)
        self._static.clear()
        return True

    def _imu_at_rest(self) -> bool:
        """Whether the IMU says the body kept still over the alignment window.

        Wheels that do not turn are not a standstill: a robot set down rocks on its tyres,
        someone leans on it. The window's gyro and accelerometer readings must scatter no
        more than ``standstill_spread`` times the datasheet's noise per sample, and the mean of
        its second half must not differ from its first half's by more than
        ``standstill_sigmas`` of what the sensor's noise allows (a rocking that has nearly
        died away, or a slow tilt, which the gyro bias would otherwise absorb). The 1e-9 lets
        noise-free synthetic streams through.
        """
        if self.standstill_sigmas is None:
            return True
        samples = self._static
        stamps = np.array([sample.stamp_s for sample in samples])
        dt = float(np.median(np.diff(stamps)))
        half = len(samples) // 2
        for readings, density in (
            (np.array([x.angular_velocity_radps for x in samples]), self.gyro_noise_density),
            (np.array([x.specific_force_mps2 for x in samples]), self.accel_noise_density),
        ):
            if np.any(readings.std(axis=0) > self.standstill_spread * density / np.sqrt(dt)):
                return False
            # The sensor's own noise, from successive differences: a slow motion (a rocking,
            # a tilt) barely changes them, and it is what the window's mean must be tested on.
            noise = np.diff(readings, axis=0).std(axis=0) / np.sqrt(2.0)
            drift = np.abs(readings[:half].mean(axis=0) - readings[half:].mean(axis=0))
            allowed = self.standstill_sigmas * noise * np.sqrt(4.0 / len(samples)) + 1e-9
            if np.any(drift > allowed):
                return False
        return True

    def _align_in_motion(self, stamp_s: float, fix_enu: np.ndarray, sigma: np.ndarray) -> bool:
        """Attitude, velocity and position from the GNSS track (module docstring)."""
        self._track.append((stamp_s, fix_enu, sigma))
        while self._track and self._track[0][0] < stamp_s - self.motion_alignment_window_s:
            self._track.popleft()
        if not self._moving:
            return False
        start = next(
            (
                entry
                for entry in self._track
                if np.hypot(*(fix_enu - entry[1])[:2]) >= self.motion_alignment_m
            ),
            None,
        )
        if start is None:
            return False
        t0, enu0, sigma0 = start
        imu = [s for s in self._recent_imu if t0 <= s.stamp_s <= stamp_s]
        if len(imu) < 2:
            return False
        span = stamp_s - t0
        w = np.mean([s.angular_velocity_radps for s in imu], axis=0)
        if abs(w[2]) * span > np.radians(3.0):
            return False  # turning: the track's bearing is not the heading
        f = np.mean([s.specific_force_mps2 for s in imu], axis=0)
        roll, pitch = _tilt_from_specific_force(f)
        track = fix_enu - enu0
        length = float(np.hypot(track[0], track[1]))
        yaw = float(np.arctan2(track[1], track[0]))
        if self._wheel_speed_mps < 0.0:
            yaw += np.pi
        self.q = quat_from_euler(roll, pitch, yaw)
        self.bg = np.zeros(3)
        self.ba = np.zeros(3)
        self.v = track / span
        self.p = fix_enu - quat_to_matrix(self.q) @ self.lever_arm_m
        horizontal_sd = float(np.hypot(np.max(sigma[:2]), np.max(sigma0[:2])))
        yaw_sd = horizontal_sd / length + np.radians(1.0)
        velocity_sd = horizontal_sd / span + 0.05
        self.P = np.diag(
            [
                *(np.maximum(sigma, self.gnss_sigma_floor_m) ** 2),
                *([velocity_sd**2] * 3),
                *([np.radians(1.0) ** 2] * 2),
                yaw_sd**2,
                *([self.accel_bias_sd**2] * 3),
                *([self.gyro_bias_sd**2] * 3),
            ]
        )
        self.stamp_s = max(stamp_s, self._recent_imu[-1].stamp_s)
        self.aligned = True
        self._fix_sd_m = np.maximum(np.maximum(sigma, sigma0), self.gnss_sigma_floor_m)
        self._static.clear()
        self._recent_imu.clear()
        self._track.clear()
        return True

    # ---------------------------------------------------------------------------------------
    # Corrections
    # ---------------------------------------------------------------------------------------

    def _on_wheels(self, message: WheelOdometry) -> None:
        previous = self._last_wheels
        if previous is not None and message.stamp_s <= previous.stamp_s:
            return
        self._last_wheels = message
        if previous is None:
            return
        dt = message.stamp_s - previous.stamp_s
        travel = message.travel_m_since(previous)
        # A wheel at rest can tick back and forth by a count; standstill is under 2 cm/s.
        self._moving = bool(np.max(np.abs(travel)) / dt > STANDSTILL_SPEED_MPS)
        speed = forward_speed_mps(message, previous, self.context.max_speed_mps)
        if speed is None:
            self.wheel_speeds_refused += 1  # a count jump, or a side's encoders disagreeing
        else:
            self._wheel_speed_mps = speed
        if not self.aligned or dt > 0.5:
            return
        slip = self.wheel_slip_per_radps * abs(float(self.gyro_radps[2] - self.bg[2]))
        self._correct_body_velocity(speed, self.wheel_speed_sd_mps + slip, self.wheel_gate_mps)

    def _correct_body_velocity(
        self, forward_mps: float | None, forward_sd_mps: float, gate_mps: float | None = None
    ) -> None:
        """The body's velocity: ``forward_mps`` along x (None: not measured), none across.

        The non-holonomic constraint (a ground robot neither slides sideways nor takes off)
        with sigma ``nonholonomic_sd_mps``; it is what makes the heading observable from
        position fixes while driving straight. A forward speed more than ``gate_mps`` from
        the filter's and outside the 99.9 % region of its innovation is not taken: encoders
        that stopped counting (a frozen stream says the robot stands while the IMU and the
        fixes say it drives), wheels spinning on wet grass.
        """
        R = quat_to_matrix(self.q)
        v_body = R.T @ self.v
        if forward_mps is not None and gate_mps is not None:
            h = R[:, 0]  # d(forward speed) / d(velocity); the attitude's share is left out
            innovation_var = float(h @ self.P[_V, _V] @ h) + forward_sd_mps**2
            bound = max(gate_mps, float(np.sqrt(GATE_CHI2_1DOF * innovation_var)))
            if abs(forward_mps - v_body[0]) > bound:
                self.wheel_speeds_refused += 1
                forward_mps = None
        rows = slice(0, 3) if forward_mps is not None else slice(1, 3)
        H = np.zeros((3, 15))
        H[:, _V] = R.T
        H[:, _TH] = skew(v_body)
        sd = np.array([forward_sd_mps, self.nonholonomic_sd_mps, self.nonholonomic_sd_mps])
        residual = np.array([forward_mps or 0.0, 0.0, 0.0]) - v_body
        self._correct(H[rows], residual[rows], np.diag(sd[rows] ** 2), gate=None)

    def _on_gnss(self, fix: GnssFix) -> None:
        if fix.quality == FixQuality.NONE:
            if self.aligned and fix.stamp_s >= self._last_fix_accepted_s:
                self._last_fix_accepted_s = -np.inf  # the receiver says it has no solution
            return
        enu = geodetic_to_enu(
            fix.latitude_deg, fix.longitude_deg, fix.height_m, self.context.geodetic_origin
        )
        sigma = np.maximum(np.asarray(fix.sigma_enu_m, dtype=float), self.gnss_sigma_floor_m)
        if not (np.all(np.isfinite(enu)) and np.all(np.isfinite(sigma))):
            return
        if not self.aligned:
            if self._first_fix_s is None:
                self._first_fix_s = fix.stamp_s
            waiting = fix.stamp_s - self._first_fix_s < self.rtk_wait_s
            usable = fix.quality == FixQuality.RTK_FIXED or not waiting
            if usable and not self._align(enu, sigma):
                self._align_in_motion(fix.stamp_s, enu, sigma)
            if self.aligned:  # the aligning fixes' SD, as believed (never under the reported)
                believed = self.believed_sd_m(fix.quality, fix.sigma_enu_m)
                self._fix_sd_m = np.maximum(believed, self._fix_sd_m)
            return
        age = self.stamp_s - fix.stamp_s
        if age < -0.05 or age > 1.0:
            return
        R = quat_to_matrix(self.q)
        predicted = self.p + R @ self.lever_arm_m
        measured = enu + self.v * max(age, 0.0)  # brought forward to the filter's time
        H = np.zeros((3, 15))
        H[:, _P] = np.eye(3)
        H[:, _TH] = -R @ skew(self.lever_arm_m)
        noise = np.diag(sigma**2)
        residual = measured - predicted
        reopening = self._rejections >= self.max_consecutive_rejections
        if reopening:
            # The filter, not the receiver, is off: reopen the position and take the fix.
            self.P[_P, _P] += np.diag(residual**2)
            gate = None
            # Or the receiver holds a wrong fix it will keep for a while: say so (the doubt
            # fades over reopen_doubt_s as the fixes keep agreeing).
            self._doubt_var_m2 = 0.5 * float(residual[:2] @ residual[:2])
            self._doubt_from_s = self.stamp_s
        else:
            gate = GATE_CHI2_3DOF
        # The gate allows for what the filter's white-noise model leaves out (the consider
        # terms of the stated covariance: the odometry's scale error since the last fix, the
        # correlated error of the fixes it averaged), else the first fixed fix after float
        # ones or an outage is refused as wrong, and then taken by a reopening.
        left_out = np.diag(self._model_error_var_m2()) if self.gate_allows_consider else None
        before = np.diag(self.P)[_P].copy()
        if self._correct(H, residual, noise, gate, left_out):
            believed = self.believed_sd_m(fix.quality, fix.sigma_enu_m)
            self._carry_correlated(before, believed)
            self._rejections = 0
            self.accepted_fixes += 1
            self._last_fix_accepted_s = self.stamp_s
            self._last_fix_quality = FixQuality(fix.quality)
            self._fix_sd_m = believed
            self._travel_since_fix_m = 0.0
            self._gap_var_m2 = 0.0
            self._disputed_var_m2 = 0.0
            if fix.quality != FixQuality.RTK_FIXED and self._doubt_now_m2() > 0.0:
                # Fixes that agree with the one a reopening took prove nothing unless they are
                # RTK fixed: float and standalone fixes share their error for minutes (after
                # corrections return, a receiver's float fixes sat 1-2 m off for 10 s and the
                # doubt had faded to 0.3 m while the estimate followed them 1.5 m off).
                self._doubt_from_s = self.stamp_s
        else:
            self._rejections += 1
            self.rejected_fixes += 1
            self._disputed_var_m2 = 0.5 * float(residual[:2] @ residual[:2])

    def _correct(
        self,
        H: np.ndarray,
        residual: np.ndarray,
        noise: np.ndarray,
        gate: float | None,
        gate_extra: np.ndarray | None = None,
    ) -> bool:
        """The Kalman update; False (nothing done) if the innovation fails ``gate``.

        ``gate_extra`` is innovation covariance the gate allows for beyond the filter's.
        """
        PHt = self.P @ H.T
        S = H @ PHt + noise
        S_inv = np.linalg.inv(S)
        if gate is not None:
            gated = S_inv if gate_extra is None else np.linalg.inv(S + gate_extra)
            if float(residual @ gated @ residual) > gate:
                return False
        K = PHt @ S_inv
        dx = K @ residual
        I_KH = np.eye(15) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ noise @ K.T
        self.P = 0.5 * (self.P + self.P.T)
        self.p = self.p + dx[_P]
        self.v = self.v + dx[_V]
        self.q = quat_multiply(self.q, quat_from_rotvec(dx[_TH]))
        self.q /= np.linalg.norm(self.q)
        self.ba = self.ba + dx[_BA]
        self.bg = self.bg + dx[_BG]
        return True


class RtkOnlyLocalizer(GnssInsEkf):
    """The NDT study's RTK arm: the GNSS/INS filter, under that study's name.

    The same filter and parameters as :class:`GnssInsEkf`; registered as ``rtk_only`` so that
    a sweep's rows and a localizer's messages say which arm of the study they are.
    """

    name = "rtk_only"
