"""A 9-axis MEMS IMU at the robot's ``imu`` site, with the error model of the INS study.

Each sample is the mean of the true specific force and angular velocity over its sample
interval, as a MEMS part's internal high-rate sampling and decimation filter give it: the
readings integrate back to the true velocity and attitude, and the tyre-scrub vibration of the
physics (hundreds of Hz) is not aliased into the 200 Hz stream.

Each accelerometer and gyroscope axis reads ``a * f + b`` (scale factor ``a``, fixed error
``b``: the unit's own, drawn from ``unit_seed``), plus a turn-on bias drawn at power-on, a
bias random walk and white noise. The magnetometer reads the configured Earth field rotated
into the IMU frame, with white noise.

Under field realism (``realism.imu``) the unit also has the datasheet's board-level zero-g
and zero-rate offsets, cross-axis sensitivity, offsets that drift as it warms up, 16-bit
quantisation and saturation at full scale, and a magnetometer with the hard- and soft-iron
residual of its calibration. What the nav stack gets is the driver's output: the raw reading
corrected with the robot's calibration (:class:`ImuDriverCalibration`: the six-position fit
of the accelerometer and a standstill average of the gyroscope, both made once on this unit,
at room temperature, in another power-on), never with the unit's true errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.optimize import least_squares

from nav_stack.messages import ImuSample
from orchard_sim.config import ImuConfig, ImuErrorSourceConfig
from orchard_sim.seeding import robot_rng, unit_rng
from orchard_sim.sensors.base import SensorBase, SensorContext
from orchard_sim.sensors.noise import (
    GaussianNoise,
    NoiseChain,
    RandomWalkBias,
    ScaleAndOffset,
    TurnOnBias,
    WhiteNoise,
)
from orchard_sim.world.magnetics import SteelPostField


@dataclass(frozen=True)
class ImuUnitErrors:
    """The deterministic errors of one IMU unit (what a calibration should find)."""

    accel_scale: np.ndarray
    accel_fixed_error_mps2: np.ndarray
    gyro_scale: np.ndarray
    gyro_fixed_error_radps: np.ndarray


def unit_errors(cfg: ImuConfig) -> ImuUnitErrors:
    """Scale factors and fixed errors of the unit ``cfg.unit_seed``."""
    rng = unit_rng(cfg.unit_seed)
    return ImuUnitErrors(
        accel_scale=1.0 + cfg.accel_scale_sd * rng.standard_normal(3),
        accel_fixed_error_mps2=cfg.accel_fixed_error_sd * rng.standard_normal(3),
        gyro_scale=1.0 + cfg.gyro_scale_sd * rng.standard_normal(3),
        gyro_fixed_error_radps=cfg.gyro_fixed_error_sd * rng.standard_normal(3),
    )


GRAVITY_MPS2 = 9.81
"""Gravity of the simulation (MuJoCo's default, which the orchard model keeps)."""

SIX_POSITIONS = np.array(
    [[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], dtype=float
)
"""Direction of 'up' in the IMU frame for each of the six positions."""

ADC_COUNTS = 65536
"""16-bit converters on every axis."""


@dataclass(frozen=True)
class ImuFieldUnit:
    """The datasheet-tolerance errors of one unit (world side: never given to the robot).

    Attributes:
        accel_misalignment, gyro_misalignment: (3, 3) identity plus cross-axis sensitivity.
        accel_zero_g_mps2, gyro_zero_rate_radps: (3,) board-level offsets.
        accel_tempco_mps2_per_k, gyro_tempco_radps_per_k: (3,) offset drift with temperature.
        mag_soft_iron: (3, 3) what the magnetometer calibration left of the soft iron.
        mag_hard_iron_t: (3,) what it left of the hard iron.
    """

    accel_misalignment: np.ndarray
    gyro_misalignment: np.ndarray
    accel_zero_g_mps2: np.ndarray
    gyro_zero_rate_radps: np.ndarray
    accel_tempco_mps2_per_k: np.ndarray
    gyro_tempco_radps_per_k: np.ndarray
    mag_soft_iron: np.ndarray
    mag_hard_iron_t: np.ndarray


def field_unit(field: ImuErrorSourceConfig, serial: int) -> ImuFieldUnit:
    """The datasheet-tolerance errors of the IMU on robot ``serial``."""
    rng = robot_rng(serial, "imu unit")

    def cross(sd: float) -> np.ndarray:
        off = sd * rng.standard_normal((3, 3))
        np.fill_diagonal(off, 0.0)
        return np.eye(3) + off

    return ImuFieldUnit(
        accel_misalignment=cross(field.accel_cross_axis_sd),
        gyro_misalignment=cross(field.gyro_cross_axis_sd),
        accel_zero_g_mps2=field.accel_zero_g_sd_mps2 * rng.standard_normal(3),
        gyro_zero_rate_radps=field.gyro_zero_rate_sd_radps * rng.standard_normal(3),
        accel_tempco_mps2_per_k=field.accel_tempco_sd_mps2_per_k * rng.standard_normal(3),
        gyro_tempco_radps_per_k=field.gyro_tempco_sd_radps_per_k * rng.standard_normal(3),
        mag_soft_iron=np.eye(3) + field.mag_soft_iron_residual * rng.standard_normal((3, 3)),
        mag_hard_iron_t=field.mag_hard_iron_residual_t * rng.standard_normal(3),
    )


@dataclass(frozen=True)
class ImuDriverCalibration:
    """The robot's calibration of its IMU, which its driver applies before publishing.

    Attributes:
        accel_scale: (3,) accelerometer scale factors found by the six-position fit.
        accel_offset_mps2: (3,) accelerometer offsets found by the same fit.
        gyro_offset_radps: (3,) gyroscope offsets found by a standstill average.
    """

    accel_scale: np.ndarray
    accel_offset_mps2: np.ndarray
    gyro_offset_radps: np.ndarray

    def apply(self, accel: np.ndarray, gyro: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Calibrated (accelerometer, gyroscope) from raw readings."""
        return (accel - self.accel_offset_mps2) / self.accel_scale, gyro - self.gyro_offset_radps


class ImuErrorModel:
    """The noise chains of the three triads; usable without a simulation (calibration).

    Args:
        cfg: The IMU section.
        field: The field error sources (``realism.imu``), or None for the ideal unit.
        serial: The robot's serial (fixes the field unit's errors).
    """

    def __init__(
        self,
        cfg: ImuConfig,
        field: ImuErrorSourceConfig | None = None,
        serial: int = 0,
        posts: SteelPostField | None = None,
    ) -> None:
        self.cfg = cfg
        self.posts = posts
        self.field = field
        self.field_unit = None if field is None else field_unit(field, serial)
        self.unit = unit_errors(cfg)
        self.accel_turn_on = TurnOnBias(cfg.accel_turn_on_bias_sd)
        self.gyro_turn_on = TurnOnBias(cfg.gyro_turn_on_bias_sd)
        self.accel = NoiseChain(
            [
                ScaleAndOffset(self.unit.accel_scale, self.unit.accel_fixed_error_mps2),
                self.accel_turn_on,
                RandomWalkBias(cfg.accel_bias_random_walk),
                WhiteNoise(cfg.accel_noise_density),
            ]
        )
        self.gyro = NoiseChain(
            [
                ScaleAndOffset(self.unit.gyro_scale, self.unit.gyro_fixed_error_radps),
                self.gyro_turn_on,
                RandomWalkBias(cfg.gyro_bias_random_walk),
                WhiteNoise(cfg.gyro_noise_density),
            ]
        )
        self.mag = GaussianNoise(cfg.magnetometer_noise_t)

    def reset(self, rng: np.random.Generator) -> None:
        """Power-on: new turn-on biases, random walks back to zero."""
        self.accel.reset(rng)
        self.gyro.reset(rng)

    def corrupt(
        self,
        specific_force: np.ndarray,
        angular_velocity: np.ndarray,
        magnetic_field: np.ndarray,
        dt_s: float,
        rng: np.random.Generator,
        time_s: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Raw (accelerometer, gyroscope, magnetometer) of a sample ``time_s`` after power-on."""
        unit = self.field_unit
        if unit is None:
            return (
                self.accel.apply(specific_force, dt_s, rng),
                self.gyro.apply(angular_velocity, dt_s, rng),
                self.mag.apply(magnetic_field, dt_s, rng),
            )
        assert self.field is not None
        warm_k = self.field.warm_up_k * (
            1.0 - math.exp(-time_s / self.field.warm_up_time_constant_s)
        )
        accel = self.accel.apply(unit.accel_misalignment @ specific_force, dt_s, rng)
        gyro = self.gyro.apply(unit.gyro_misalignment @ angular_velocity, dt_s, rng)
        mag = self.mag.apply(unit.mag_soft_iron @ magnetic_field + unit.mag_hard_iron_t, dt_s, rng)
        accel_range = self.field.accel_full_scale_g * GRAVITY_MPS2
        gyro_range = float(np.radians(self.field.gyro_full_scale_dps))
        return (
            _readout(
                accel, unit.accel_zero_g_mps2, unit.accel_tempco_mps2_per_k, warm_k, accel_range
            ),
            _readout(
                gyro, unit.gyro_zero_rate_radps, unit.gyro_tempco_radps_per_k, warm_k, gyro_range
            ),
            mag,
        )

    def calibrate(self, rng: np.random.Generator, seconds: float = 10.0) -> ImuDriverCalibration:
        """The robot's calibration of this unit, made once in a power-on of its own.

        At room temperature: the six-position fit of the accelerometer (``seconds`` in each
        position) and a standstill average of the gyroscope (``realism.imu.gyro_calibration_s``).

        The mean reading in each position is drawn from what the unit gives over that time
        (its deterministic errors, the session's turn-on biases, the mean of the white noise);
        the fit itself is the one ``orchard-sim imu-calibration`` runs.
        """
        assert self.field_unit is not None and self.field is not None
        unit, cfg = self.field_unit, self.cfg
        accel_on = cfg.accel_turn_on_bias_sd * rng.standard_normal(3)
        gyro_on = cfg.gyro_turn_on_bias_sd * rng.standard_normal(3)
        up = GRAVITY_MPS2 * SIX_POSITIONS
        means = (
            self.unit.accel_scale * (up @ unit.accel_misalignment.T)
            + self.unit.accel_fixed_error_mps2
            + accel_on
            + unit.accel_zero_g_mps2
            + cfg.accel_noise_density / np.sqrt(seconds) * rng.standard_normal((6, 3))
        )
        scale, offset = fit_scale_and_offset(means, GRAVITY_MPS2)
        standstill = self.field.gyro_calibration_s
        gyro_offset = (
            self.unit.gyro_fixed_error_radps
            + gyro_on
            + unit.gyro_zero_rate_radps
            + cfg.gyro_noise_density / np.sqrt(standstill) * rng.standard_normal(3)
        )
        return ImuDriverCalibration(scale, offset, gyro_offset)


def fit_scale_and_offset(
    mean_readings: np.ndarray, g_mps2: float = GRAVITY_MPS2
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares on |(f - b) / a| = g over the positions; returns (a, b)."""

    def residual(params: np.ndarray) -> np.ndarray:
        a, b = params[:3], params[3:]
        return np.linalg.norm((mean_readings - b) / a, axis=1) - g_mps2

    fit = least_squares(residual, np.concatenate([np.ones(3), np.zeros(3)]), method="lm")
    return fit.x[:3], fit.x[3:]


@numba.njit(cache=True, nogil=True)
def _readout(
    value: np.ndarray, offset: np.ndarray, tempco: np.ndarray, warm_k: float, full_scale: float
) -> np.ndarray:
    """A 16-bit converter's reading of ``value + offset + tempco * warm_k``.

    Saturated at full scale, quantised (rounding half to even, as ``np.round``). Compiled: in
    NumPy these few operations on three numbers cost about 30 us a sample, 200 samples a
    simulated second (the numbers are the same to the bit).
    """
    lsb = 2.0 * full_scale / ADC_COUNTS
    out = np.empty(len(value))
    for i in range(len(value)):
        counts = np.rint(((value[i] + offset[i]) + tempco[i] * warm_k) / lsb)
        out[i] = min(max(counts, -ADC_COUNTS // 2), ADC_COUNTS // 2 - 1) * lsb
    return out


class Imu(SensorBase):
    """The IMU sensor.

    Args:
        cfg: IMU section of the scenario.
        field: The field error sources (``realism.imu``), or None for the ideal unit.
        serial: The robot's serial (fixes the field unit's errors and its calibration).
        posts: The steel posts' field, added to the Earth's (field realism), or None.
    """

    name = "imu"

    def __init__(
        self,
        cfg: ImuConfig,
        field: ImuErrorSourceConfig | None = None,
        serial: int = 0,
        posts: SteelPostField | None = None,
    ) -> None:
        self.cfg = cfg
        self.posts = posts
        self.rate_hz = cfg.rate_hz
        self.latency_s = cfg.latency_s
        self.errors = ImuErrorModel(cfg, field, serial)
        self.calibration = (
            None if field is None else self.errors.calibrate(robot_rng(serial, "imu calibration"))
        )
        self.field_world_t = np.asarray(cfg.magnetic_field_enu_t, dtype=float)
        self._last_stamp_s = 0.0
        self._last_integral = np.zeros(6)

    def reset(self, rng: np.random.Generator) -> None:
        """Power-on."""
        self.errors.reset(rng)
        self._last_stamp_s = 0.0
        self._last_integral = np.zeros(6)

    def measure(self, state: SensorContext, rng: np.random.Generator) -> ImuSample:
        """The sample at ``state.stamp_s``: the mean over the interval since the last one."""
        integral = state.imu_integral_at(state.stamp_s)
        interval = max(state.stamp_s - self._last_stamp_s, 1e-12)
        mean = (integral - self._last_integral) / interval
        self._last_stamp_s, self._last_integral = state.stamp_s, integral
        force, omega = mean[:3], mean[3:]
        # The IMU site is aligned with base_link; the orientation of the current physics step
        # (at most one 2 ms step after the stamp) is exact to well under the field noise.
        field_world = self.field_world_t
        if self.posts is not None:
            field_world = field_world + self.posts.field_at(state.site_position_now("imu"))
        field = state.base_rotation().T @ field_world
        accel, gyro, mag = self.errors.corrupt(
            force, omega, field, 1.0 / self.rate_hz, rng, state.stamp_s
        )
        if self.calibration is not None:
            accel, gyro = self.calibration.apply(accel, gyro)
        return ImuSample(state.stamp_s, accel, gyro, mag)
