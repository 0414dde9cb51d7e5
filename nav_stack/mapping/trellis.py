"""The trellis reference map: filters that keep posts, wires and trunks, as the study did.

From a raw orchard map: voxel down-sampling; pass-through on height above the ground (drops
the ground and low clutter, and the crowns above the trellis); statistical outlier removal;
and a row-wise pass-through that keeps a band around each tree row and cuts away what lies
in the alleys between the trellises (overhanging canopy, people, weeds). What is left is the
part of the orchard that stays put from season to season.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from nav_stack.geometry import project_on_polyline
from nav_stack.localization.ndt import voxel_downsample
from nav_stack.planning.vector_map import VectorMap


@dataclass(frozen=True)
class TrellisFilter:
    """Parameters of the trellis filter chain.

    Attributes:
        voxel_m: Down-sampling voxel.
        min_height_m: Lowest height above the ground kept.
        max_height_m: Highest height above the ground kept.
        ground_cell_m: Cell of the ground-height grid (ground = 2nd percentile per cell).
        outlier_neighbours: k of the statistical outlier removal.
        outlier_std_ratio: Points whose mean neighbour distance exceeds the mean by this many
            SDs are removed.
        row_half_width_m: Half width of the band kept around each row line.
    """

    voxel_m: float = 0.1
    min_height_m: float = 0.3
    max_height_m: float = 3.2
    ground_cell_m: float = 2.0
    outlier_neighbours: int = 10
    outlier_std_ratio: float = 2.0
    row_half_width_m: float = 0.9


def ground_height(
    points_m: np.ndarray, cell_m: float, reference_m: np.ndarray | None = None
) -> np.ndarray:
    """Ground height under each point: a low percentile (2 %) of z in its grid cell.

    Args:
        points_m: (N, 3) points to give a ground height.
        cell_m: Grid cell edge.
        reference_m: The cloud that shows the ground (default ``points_m``); cells it does
            not cover get its overall low percentile.
    """
    reference_m = points_m if reference_m is None else reference_m
    ref_keys = _cell_keys(reference_m, cell_m)
    unique, inverse = np.unique(ref_keys, return_inverse=True)
    order = np.lexsort((reference_m[:, 2], inverse))
    starts = np.searchsorted(inverse[order], np.arange(len(unique)))
    counts = np.bincount(inverse, minlength=len(unique))
    cell_ground = reference_m[order[starts + (0.02 * (counts - 1)).astype(int)], 2]
    keys = _cell_keys(points_m, cell_m)
    pos = np.minimum(np.searchsorted(unique, keys), len(unique) - 1)
    fallback = float(np.percentile(reference_m[:, 2], 2)) if len(reference_m) else 0.0
    return np.where(unique[pos] == keys, cell_ground[pos], fallback)


def _cell_keys(points_m: np.ndarray, cell_m: float) -> np.ndarray:
    ij = np.floor(points_m[:, :2] / cell_m).astype(np.int64)
    return ij[:, 0] * 1_000_003 + ij[:, 1]


def statistical_outlier_removal(points_m: np.ndarray, k: int, std_ratio: float) -> np.ndarray:
    """Drop points whose mean distance to their k neighbours is unusually large."""
    if len(points_m) <= k:
        return points_m
    distances, _ = cKDTree(points_m).query(points_m, k + 1)
    mean = distances[:, 1:].mean(axis=1)
    return points_m[mean <= mean.mean() + std_ratio * mean.std()]


def row_band(
    points_m: np.ndarray, row_lines_xy: list[np.ndarray], half_width_m: float
) -> np.ndarray:
    """Keep the points within ``half_width_m`` of any row line (polylines in x, y)."""
    keep = np.zeros(len(points_m), dtype=bool)
    for line in row_lines_xy:
        keep |= project_on_polyline(points_m[:, :2], line).distance_m <= half_width_m
    return points_m[keep]


def trellis_map(
    raw_m: np.ndarray, row_lines_xy: list[np.ndarray], params: TrellisFilter = TrellisFilter()
) -> np.ndarray:
    """The trellis reference map of a raw map (the filter chain of the module docstring)."""
    points = voxel_downsample(raw_m, params.voxel_m)
    height = points[:, 2] - ground_height(points, params.ground_cell_m)
    points = points[(height >= params.min_height_m) & (height <= params.max_height_m)]
    points = statistical_outlier_removal(
        points, params.outlier_neighbours, params.outlier_std_ratio
    )
    return row_band(points, row_lines_xy, params.row_half_width_m)


def row_lines(vector_map: VectorMap) -> list[np.ndarray]:
    """The tree rows' lines as the map gives them: each alley's centre-line ± its half width."""
    lines = []
    for alley in range(vector_map.n_alleys):
        lanes = vector_map.alley_lanes(alley, True)
        xy, _ = vector_map.lane_polyline(lanes)
        heading = np.append(vector_map.dt_dir_rad[lanes], vector_map.dt_dir_rad[lanes[-1]])
        left = np.column_stack([-np.sin(heading), np.cos(heading)])
        lw = np.append(vector_map.dt_lw_m[lanes], vector_map.dt_lw_m[lanes[-1]])
        rw = np.append(vector_map.dt_rw_m[lanes], vector_map.dt_rw_m[lanes[-1]])
        lines += [xy + lw[:, None] * left, xy - rw[:, None] * left]
    return lines
