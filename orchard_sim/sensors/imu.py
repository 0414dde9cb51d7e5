"""A 9-axis MEMS IMU at the robot's ``imu`` site, with the error model of the INS study.

Each sample is the mean of the true specific force and angular velocity over its sample
interval, as a MEMS part's internal high-rate sampling and decimation filter give it: the
readings integrate back to the true velocity and attitude, and the tyre-scrub vibration of the
physics (hundreds of Hz) is not aliased into the 200 Hz stream.

Each accelerometer and gyroscope axis reads ``a * f + b`` (scale factor ``a``, fixed error
``b``: the unit's own, drawn from ``unit_seed``), plus a turn-on bias drawn at power-on, a
bias random walk and white noise. The magnetometer reads the configured Earth field rotated
into the IMU frame, with white noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nav_stack.messages import ImuSample
from orchard_sim.config import ImuConfig
from orchard_sim.seeding import unit_rng
from orchard_sim.sensors.base import SensorBase, SensorContext
from orchard_sim.sensors.noise import (
    GaussianNoise,
    NoiseChain,
    RandomWalkBias,
    ScaleAndOffset,
    TurnOnBias,
    WhiteNoise,
)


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


class ImuErrorModel:
    """The noise chains of the three triads; usable without a simulation (calibration)."""

    def __init__(self, cfg: ImuConfig) -> None:
        self.cfg = cfg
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
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measured (accelerometer, gyroscope, magnetometer) for one sample."""
        return (
            self.accel.apply(specific_force, dt_s, rng),
            self.gyro.apply(angular_velocity, dt_s, rng),
            self.mag.apply(magnetic_field, dt_s, rng),
        )


class Imu(SensorBase):
    """The IMU sensor.

    Args:
        cfg: IMU section of the scenario.
    """

    name = "imu"

    def __init__(self, cfg: ImuConfig) -> None:
        self.cfg = cfg
        self.rate_hz = cfg.rate_hz
        self.latency_s = cfg.latency_s
        self.errors = ImuErrorModel(cfg)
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
        field = state.base_rotation().T @ self.field_world_t
        accel, gyro, mag = self.errors.corrupt(force, omega, field, 1.0 / self.rate_hz, rng)
        return ImuSample(state.stamp_s, accel, gyro, mag)
