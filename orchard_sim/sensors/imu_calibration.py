"""Six-position static calibration of an IMU's accelerometer (the INS study's method).

The IMU is held still with each axis in turn pointing up and down. In every position the
true specific force has magnitude g, so the scale factors ``a`` and offsets ``b`` of the
model f_meas = a * f + b are found by least squares on |(f_meas - b) / a| = g. The offsets
found include the turn-on bias of the session (a single session cannot tell them apart).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from orchard_sim.config import ImuConfig
from orchard_sim.sensors.imu import (
    GRAVITY_MPS2,
    SIX_POSITIONS,
    ImuErrorModel,
    fit_scale_and_offset,
)


@dataclass(frozen=True)
class CalibrationResult:
    """Estimated and true accelerometer errors (true offsets include the turn-on bias)."""

    scale_estimated: np.ndarray
    offset_estimated_mps2: np.ndarray
    scale_true: np.ndarray
    offset_true_mps2: np.ndarray

    @property
    def scale_error(self) -> np.ndarray:
        """Estimated minus true scale factor, per axis."""
        return self.scale_estimated - self.scale_true

    @property
    def offset_error_mps2(self) -> np.ndarray:
        """Estimated minus true offset, per axis."""
        return self.offset_estimated_mps2 - self.offset_true_mps2


def record_six_positions(
    cfg: ImuConfig, seconds_per_position: float, rng: np.random.Generator
) -> tuple[np.ndarray, ImuErrorModel]:
    """Mean accelerometer reading (6, 3) in each position, held still for the given time."""
    model = ImuErrorModel(cfg)
    model.reset(rng)
    dt = 1.0 / cfg.rate_hz
    n = round(seconds_per_position * cfg.rate_hz)
    zero, field = np.zeros(3), np.zeros(3)
    means = []
    for up in SIX_POSITIONS:
        truth = GRAVITY_MPS2 * up  # specific force at rest points up
        samples = [model.corrupt(truth, zero, field, dt, rng)[0] for _ in range(n)]
        means.append(np.mean(samples, axis=0))
    return np.array(means), model


def six_position_calibration(
    cfg: ImuConfig, seconds_per_position: float = 10.0, seed: int = 0
) -> CalibrationResult:
    """Simulate the six-position procedure for the unit of ``cfg`` and score it."""
    rng = np.random.default_rng(seed)
    means, model = record_six_positions(cfg, seconds_per_position, rng)
    scale, offset = fit_scale_and_offset(means)
    return CalibrationResult(
        scale_estimated=scale,
        offset_estimated_mps2=offset,
        scale_true=model.unit.accel_scale,
        offset_true_mps2=model.unit.accel_fixed_error_mps2 + model.accel_turn_on.bias,
    )
