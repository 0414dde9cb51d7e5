"""Ground patches of their own friction: firm dry ground, wet grass, bare soil.

The orchard's ground is cut into square cells; each cell's kind is a property of the place
(:func:`orchard_sim.seeding.place_uniform` of the cell and the run's seed), so the same
orchard has the same wet patches in every run and on the mapping day.
"""

from __future__ import annotations

import numpy as np

from orchard_sim.config import GroundPatchConfig
from orchard_sim.seeding import place_uniform

_SALT = 0x47524F554E44  # "GROUND": keeps these cells apart from other hashed places


class GroundPatches:
    """Friction of the ground at any point.

    Args:
        cfg: The patches (``realism.ground``).
        dry_friction: Friction of firm dry ground (``orchard.terrain.friction``).
        seed: The run's seed (the orchard's).
    """

    def __init__(self, cfg: GroundPatchConfig, dry_friction: float, seed: int) -> None:
        self.cfg = cfg
        self.dry_friction = dry_friction
        self._salt = np.uint64(_SALT) + np.uint64(seed)
        self._last_cells = np.zeros((0, 2), np.int64)
        self._last_friction = np.zeros(0)

    def friction_at(self, xy_m: np.ndarray) -> np.ndarray:
        """(N,) sliding friction at world points (N, 2)."""
        cfg = self.cfg
        cells = np.floor(np.atleast_2d(xy_m) / cfg.patch_size_m).astype(np.int64)
        # The wheels stay in their cells for many control steps (cells are metres wide).
        if np.array_equal(cells, self._last_cells):
            return self._last_friction.copy()
        u = place_uniform(cells[:, 0], cells[:, 1], np.full(len(cells), self._salt))
        wet = u < cfg.wet_grass_fraction
        bare = ~wet & (u < cfg.wet_grass_fraction + cfg.bare_soil_fraction)
        friction = np.where(
            wet, cfg.wet_grass_friction, np.where(bare, cfg.bare_soil_friction, self.dry_friction)
        )
        self._last_cells, self._last_friction = cells, friction
        return friction.copy()
