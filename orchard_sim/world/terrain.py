"""Ground of the orchard: a plane, or a heightfield with slope and roughness.

The heightfield is a world-aligned grid of heights (metres, ENU). The same grid becomes
MuJoCo's ``hfield`` and the triangles the ray caster hits, and :meth:`Terrain.height_at`
answers the ground height under any point (used to stand trees and posts on the ground and
to place the robot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from orchard_sim.config import TerrainConfig


@dataclass(frozen=True, eq=False)
class Terrain:
    """Ground heights on a regular grid.

    Attributes:
        origin_xy_m: World position of the south-west corner (grid node (0, 0)).
        size_xy_m: Extent of the ground along x and y.
        resolution_m: Grid spacing.
        heights_m: (n_y, n_x) ground height of each node; row index is y, column index is x.
        flat: True when the ground is the plane z = 0 (heights are all zero).
        friction: Sliding friction of the ground.
    """

    origin_xy_m: np.ndarray
    size_xy_m: tuple[float, float]
    resolution_m: float
    heights_m: np.ndarray
    flat: bool
    friction: float

    @property
    def centre_xy_m(self) -> np.ndarray:
        """World position of the centre of the ground."""
        return self.origin_xy_m + 0.5 * np.asarray(self.size_xy_m)

    def height_at(self, xy_m: np.ndarray) -> np.ndarray:
        """Ground height under world points, by bilinear interpolation of the grid.

        Args:
            xy_m: (..., 2) world positions; points outside the grid take the edge height.

        Returns:
            (...) heights in metres.
        """
        xy_m = np.asarray(xy_m, dtype=float)
        if self.flat:
            return np.zeros(xy_m.shape[:-1])
        n_y, n_x = self.heights_m.shape
        grid = (xy_m - self.origin_xy_m) / self.resolution_m
        gx = np.clip(grid[..., 0], 0.0, n_x - 1.000001)
        gy = np.clip(grid[..., 1], 0.0, n_y - 1.000001)
        ix, iy = np.floor(gx).astype(int), np.floor(gy).astype(int)
        fx, fy = gx - ix, gy - iy
        h = self.heights_m
        return (
            h[iy, ix] * (1 - fx) * (1 - fy)
            + h[iy, ix + 1] * fx * (1 - fy)
            + h[iy + 1, ix] * (1 - fx) * fy
            + h[iy + 1, ix + 1] * fx * fy
        )


def generate_terrain(
    cfg: TerrainConfig,
    bounds_xy_m: np.ndarray,
    row_heading_rad: float,
    rng: np.random.Generator,
) -> Terrain:
    """Make the ground for an orchard.

    Args:
        cfg: Terrain section of the scenario.
        bounds_xy_m: (2, 2) world bounding box [[x_min, y_min], [x_max, y_max]] to cover.
        row_heading_rad: Direction of the rows; the slopes are along and across it.
        rng: Random generator for the roughness.

    Returns:
        The terrain. Flat configurations give the plane z = 0 without a grid of noise.
    """
    res = cfg.resolution_m
    lo = np.floor(bounds_xy_m[0] / res) * res
    hi = np.ceil(bounds_xy_m[1] / res) * res
    n_x = round((hi[0] - lo[0]) / res) + 1
    n_y = round((hi[1] - lo[1]) / res) + 1
    size = ((n_x - 1) * res, (n_y - 1) * res)
    if cfg.is_flat:
        return Terrain(lo, size, res, np.zeros((2, 2)), flat=True, friction=cfg.friction)
    xs = lo[0] + res * np.arange(n_x)
    ys = lo[1] + res * np.arange(n_y)
    x, y = np.meshgrid(xs, ys)
    along = x * np.cos(row_heading_rad) + y * np.sin(row_heading_rad)
    across = -x * np.sin(row_heading_rad) + y * np.cos(row_heading_rad)
    heights = along * np.tan(np.radians(cfg.slope_along_rows_deg)) + across * np.tan(
        np.radians(cfg.slope_across_rows_deg)
    )
    if cfg.roughness_m > 0.0:
        # White noise low-passed to the requested correlation length, rescaled to the RMS.
        noise = gaussian_filter(
            rng.standard_normal((n_y, n_x)), sigma=cfg.roughness_wavelength_m / res, mode="wrap"
        )
        noise -= noise.mean()
        heights = heights + noise * (cfg.roughness_m / max(noise.std(), 1e-12))
    return Terrain(lo, size, res, heights, flat=False, friction=cfg.friction)
