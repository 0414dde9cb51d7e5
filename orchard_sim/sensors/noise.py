"""Composable noise models: every sensor channel corrupts its true value with these pieces.

Each piece is a small object with ``reset(rng)`` (draw what is fixed for a power-on, such as
a turn-on bias) and ``apply(value, dt_s, rng)`` (corrupt one sample). A :class:`NoiseChain`
applies pieces in order. Vectors are per axis: every piece works on arrays of shape (3,) or
(N, 3) as well as scalars.

The IMU's deterministic errors follow the reference INS study's model f_meas = a * f + b: a
per-axis scale factor ``a = 1 + s`` and a fixed error ``b``; stochastic errors are white noise
given as a density (unit/sqrt(Hz)) and a bias random walk (unit/s/sqrt(Hz)).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


class NoisePiece:
    """One stage of a noise model."""

    def reset(self, rng: np.random.Generator) -> None:
        """Draw what stays fixed from power-on (default: nothing)."""

    def apply(self, value: np.ndarray, dt_s: float, rng: np.random.Generator) -> np.ndarray:
        """Corrupt one sample taken ``dt_s`` after the previous one."""
        raise NotImplementedError


@dataclass
class WhiteNoise(NoisePiece):
    """Gaussian white noise of a given density: sigma per sample = density / sqrt(dt)."""

    density: np.ndarray | float

    def apply(self, value: np.ndarray, dt_s: float, rng: np.random.Generator) -> np.ndarray:
        """Corrupt one sample."""
        sigma = np.asarray(self.density) / np.sqrt(dt_s)
        return value + sigma * rng.standard_normal(np.shape(value))


@dataclass
class GaussianNoise(NoisePiece):
    """Gaussian noise of a fixed standard deviation per sample (e.g. a LiDAR's range noise)."""

    sigma: np.ndarray | float

    def apply(self, value: np.ndarray, dt_s: float, rng: np.random.Generator) -> np.ndarray:
        """Corrupt one sample."""
        return value + np.asarray(self.sigma) * rng.standard_normal(np.shape(value))


@dataclass
class RandomWalkBias(NoisePiece):
    """A bias that starts at zero at power-on and random-walks with a given density."""

    density: np.ndarray | float
    size: int = 3
    bias: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.bias = np.zeros(self.size)

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the power-on state."""
        self.bias = np.zeros(self.size)

    def apply(self, value: np.ndarray, dt_s: float, rng: np.random.Generator) -> np.ndarray:
        """Corrupt one sample."""
        self.bias = self.bias + np.asarray(self.density) * np.sqrt(dt_s) * rng.standard_normal(
            self.size
        )
        return value + self.bias


@dataclass
class TurnOnBias(NoisePiece):
    """A constant bias drawn at each power-on with the given SD per axis."""

    sigma: np.ndarray | float
    size: int = 3
    bias: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.bias = np.zeros(self.size)

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the power-on state."""
        self.bias = np.asarray(self.sigma) * rng.standard_normal(self.size)

    def apply(self, value: np.ndarray, dt_s: float, rng: np.random.Generator) -> np.ndarray:
        """Corrupt one sample."""
        return value + self.bias


@dataclass
class ScaleAndOffset(NoisePiece):
    """The deterministic error f_meas = scale * f + offset, per axis (fixed for a unit)."""

    scale: np.ndarray
    offset: np.ndarray

    def apply(self, value: np.ndarray, dt_s: float, rng: np.random.Generator) -> np.ndarray:
        """Corrupt one sample."""
        return self.scale * value + self.offset


@dataclass
class NoiseChain(NoisePiece):
    """Pieces applied in order."""

    pieces: Sequence[NoisePiece]

    def reset(self, rng: np.random.Generator) -> None:
        """Draw the power-on state."""
        for piece in self.pieces:
            piece.reset(rng)

    def apply(self, value: np.ndarray, dt_s: float, rng: np.random.Generator) -> np.ndarray:
        """Corrupt one sample."""
        for piece in self.pieces:
            value = piece.apply(value, dt_s, rng)
        return value


class GaussMarkov:
    """First-order Gauss-Markov process per axis with a given stationary SD."""

    def __init__(self, time_constant_s: float, size: int = 3) -> None:
        self.time_constant_s = time_constant_s
        self.value = np.zeros(size)

    def reset(self) -> None:
        """Back to zero."""
        self.value[:] = 0.0

    def step(self, sigma: np.ndarray | float, dt_s: float, rng: np.random.Generator) -> np.ndarray:
        """Advance by ``dt_s`` with stationary SD ``sigma``; returns the new value."""
        phi = np.exp(-dt_s / self.time_constant_s)
        self.value = phi * self.value + np.sqrt(1 - phi**2) * np.asarray(sigma) * (
            rng.standard_normal(self.value.shape)
        )
        return self.value


def allan_deviation(samples: np.ndarray, dt_s: float, taus_s: np.ndarray) -> np.ndarray:
    """Overlapping Allan deviation of a (N,) rate signal at averaging times ``taus_s``."""
    theta = np.concatenate([[0.0], np.cumsum(samples) * dt_s])
    out = np.empty(len(taus_s))
    for i, tau in enumerate(taus_s):
        m = max(1, round(tau / dt_s))
        d = theta[2 * m :] - 2.0 * theta[m:-m] + theta[: -2 * m]
        out[i] = np.sqrt(np.mean(d**2) / (2.0 * (m * dt_s) ** 2))
    return out
