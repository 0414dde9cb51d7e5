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
``(5,)``           the run's seed         how the orchard changed since it was mapped
                                          (``realism.orchard_changes``)
``(4, crc32(p))``  the robot's serial     field realism: what is fixed for one robot,
                                          purpose ``p`` (its calibration errors, each
                                          laser's offsets, its tyres, its IMU's
                                          datasheet-tolerance errors); the serial is
                                          ``realism.robot_serial``, else the run's seed
=================  =====================  ==========================================

A later day of the same run (the mapping drive under field realism, ``day=1``) takes sensor
noise from ``(1, crc32(n), day)``: another sky, other turn-on biases, other draws.

``(0,)``, ``(1,)`` and ``(3,)`` are the first, second and fourth children of
``SeedSequence(seed).spawn``; ``(2,)`` of the run's seed is not used.

Properties of a place rather than draws in sequence (whether a ray passes the leaves at one
spot of a cluster, which ground patch is wet) come from :func:`place_uniform`, a stateless
hash of integer coordinates: the same place answers alike in every sweep and every process.
"""

from __future__ import annotations

import zlib

import numpy as np

WORLD_KEY = (0,)
SENSOR_NOISE_KEY = 1
UNIT_KEY = (2,)
SURVEY_KEY = (3,)
ROBOT_KEY = 4
CHANGES_KEY = (5,)


def _stream(entropy: int, key: tuple[int, ...]) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=key))


def world_rng(seed: int) -> np.random.Generator:
    """The orchard's stream (layout, terrain, canopy) of a run with ``seed``."""
    return _stream(seed, WORLD_KEY)


def survey_rng(seed: int) -> np.random.Generator:
    """The survey-error stream (tag map, surveyed posts) of a run with ``seed``."""
    return _stream(seed, SURVEY_KEY)


def sensor_rng(seed: int, name: str, day: int = 0) -> np.random.Generator:
    """Sensor ``name``'s noise stream in a run with ``seed`` (on ``day``, 0 = the run's own).

    Keyed by a stable hash of the name, so each sensor's noise depends on nothing but the seed
    and its name: adding or removing a sensor never changes another's.
    """
    key: tuple[int, ...] = (SENSOR_NOISE_KEY, zlib.crc32(name.encode()))
    return _stream(seed, key if day == 0 else (*key, day))


def orchard_change_rng(seed: int) -> np.random.Generator:
    """The stream of how the orchard of a run with ``seed`` changed since it was mapped."""
    return _stream(seed, CHANGES_KEY)


def robot_rng(serial: int, purpose: str) -> np.random.Generator:
    """The stream of what is fixed for one robot (serial ``serial``), for ``purpose``."""
    return _stream(serial, (ROBOT_KEY, zlib.crc32(purpose.encode())))


def unit_rng(unit_seed: int) -> np.random.Generator:
    """The stream of one sensor unit's own errors (its serial number ``unit_seed``)."""
    return _stream(unit_seed, UNIT_KEY)


HASH_MULTIPLIERS = (
    0x9E3779B97F4A7C15,
    0xC2B2AE3D27D4EB4F,
    0x165667B19E3779F9,
    0xD6E8FEB86659FD93,
)
"""What :func:`place_uniform` multiplies each column by (compiled twins use the same)."""

SPLITMIX_MULTIPLIERS = (0xBF58476D1CE4E5B9, 0x94D049BB133111EB)
"""The two multiplications of SplitMix64's finaliser (after shifts by 30, 27, then 31)."""


def place_uniform(*columns: np.ndarray) -> np.ndarray:
    """A uniform number in [0, 1) for each row of up to four integer columns (a place).

    The columns (cell indices, an object's index plus a salt) are mixed by multiplication
    and xor, then SplitMix64's finaliser; no state, so a place always gets the same number.
    """
    if not 1 <= len(columns) <= len(HASH_MULTIPLIERS):
        raise ValueError(f"place_uniform takes 1 to 4 columns, got {len(columns)}")
    with np.errstate(over="ignore"):
        key = np.zeros(np.shape(columns[0]), dtype=np.uint64)
        for column, multiplier in zip(columns, HASH_MULTIPLIERS, strict=False):
            key ^= np.asarray(column).astype(np.uint64) * np.uint64(multiplier)
        key ^= key >> np.uint64(30)
        key *= np.uint64(SPLITMIX_MULTIPLIERS[0])
        key ^= key >> np.uint64(27)
        key *= np.uint64(SPLITMIX_MULTIPLIERS[1])
        key ^= key >> np.uint64(31)
    return (key >> np.uint64(11)).astype(float) / float(1 << 53)
