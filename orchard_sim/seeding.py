"""Every random stream of a run, derived from one seed in one way.

A stream is ``numpy.random.SeedSequence(entropy, spawn_key=key)``: the run's seed (or a sensor
unit's serial number) and a key that names the purpose. Keys are fixed, so adding a consumer
of one stream never changes the numbers of another, and a new purpose takes a new key (never
one of these):

=================  =====================  ==========================================
key                entropy                what it draws
=================  =====================  ==========================================
``(0,)``           the run's seed         the orchard: planting, terrain, canopy
``(1, crc32(n))``  the run's seed         sensor ``n``'s noise (its turn-on biases too)
``(2,)``           the unit's serial      a sensor unit's own errors (``imu.unit_seed``:
                                          scale factors and fixed errors, what a
                                          calibration finds); not the run's seed, so
                                          one unit keeps its errors across runs
``(3,)``           the run's seed         the surveyor's errors (tag map, posts)
=================  =====================  ==========================================

``(0,)``, ``(1,)`` and ``(3,)`` are the first, second and fourth children of
``SeedSequence(seed).spawn``; ``(2,)`` of the run's seed is not used.
"""

from __future__ import annotations

import zlib

import numpy as np

WORLD_KEY = (0,)
SENSOR_NOISE_KEY = 1
UNIT_KEY = (2,)
SURVEY_KEY = (3,)


def _stream(entropy: int, key: tuple[int, ...]) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=key))


def world_rng(seed: int) -> np.random.Generator:
    """The orchard's stream (layout, terrain, canopy) of a run with ``seed``."""
    return _stream(seed, WORLD_KEY)


def survey_rng(seed: int) -> np.random.Generator:
    """The survey-error stream (tag map, surveyed posts) of a run with ``seed``."""
    return _stream(seed, SURVEY_KEY)


def sensor_rng(seed: int, name: str) -> np.random.Generator:
    """Sensor ``name``'s noise stream in a run with ``seed``.

    Keyed by a stable hash of the name, so each sensor's noise depends on nothing but the seed
    and its name: adding or removing a sensor never changes another's.
    """
    return _stream(seed, (SENSOR_NOISE_KEY, zlib.crc32(name.encode())))


def unit_rng(unit_seed: int) -> np.random.Generator:
    """The stream of one sensor unit's own errors (its serial number ``unit_seed``)."""
    return _stream(unit_seed, UNIT_KEY)
