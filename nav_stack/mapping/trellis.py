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
    """Ground height under each point: the local ground plane of the reference cloud.

    Each grid cell's ground sample is its point at a low percentile (2 %) of z, where that
    point lies (not the cell's centre). Under a point, the ground is the least-squares plane
    through the samples of its cell and the eight around it; a sample more than
    :data:`GROUND_OUTLIER_M` above the plane of its own cell (a cell that saw only canopy) is
    left out and the planes fitted again. A plane follows a slope, where a cell's low
    percentile alone sits at its downhill edge (0.14 m below the middle of a 2 m cell at 8°,
    enough to let the ground through a 0.3 m height filter); with fewer than three samples
    around, or samples on a line, the ground is their mean.

    Args:
        points_m: (N, 3) points to give a ground height.
        cell_m: Grid cell edge.
        reference_m: The cloud that shows the ground (default ``points_m``); points with no
            sample in the 3 x 3 cells around them get its overall low percentile.
    """
    reference_m = points_m if reference_m is None else reference_m
    if len(reference_m) == 0:
        return np.zeros(len(points_m))
    fallback = float(np.percentile(reference_m[:, 2], 2))
    ref_keys = _cell_keys(reference_m, cell_m)
    unique, inverse = np.unique(ref_keys, return_inverse=True)
    order = np.lexsort((reference_m[:, 2], inverse))
    starts = np.searchsorted(inverse[order], np.arange(len(unique)))
    counts = np.bincount(inverse, minlength=len(unique))
    samples = reference_m[order[starts + (0.02 * (counts - 1)).astype(int)]]
    plane = _GroundPlanes(samples, cell_m)
    own = plane.height(samples)
    plane = _GroundPlanes(samples[samples[:, 2] <= own + GROUND_OUTLIER_M], cell_m)
    height = plane.height(points_m)
    return np.where(np.isnan(height), fallback, height)


GROUND_OUTLIER_M = 0.25
"""A cell's ground sample this far above its neighbourhood's plane is not ground."""


class _GroundPlanes:
    """Least-squares planes through ground samples over the 3 x 3 cells around each cell.

    The sums of the normal equations are kept on a dense grid (padded by one cell), in each
    cell's own coordinates (from its lower corner: well conditioned however far the orchard
    lies from the origin), and added up over the neighbours with the shift of each.
    """

    def __init__(self, samples_m: np.ndarray, cell_m: float) -> None:
        self.cell_m = cell_m
        ij = np.floor(samples_m[:, :2] / cell_m).astype(np.int64)
        self.origin = ij.min(axis=0) - 1
        self.shape = tuple(ij.max(axis=0) - self.origin + 2)
        u, v = (samples_m[:, :2] - ij * cell_m).T
        z = samples_m[:, 2]
        terms = (np.ones_like(z), u, v, z, u * u, u * v, v * v, u * z, v * z)
        cells = tuple((ij - self.origin).T)
        own = np.zeros((len(terms), *self.shape))
        for k, term in enumerate(terms):
            np.add.at(own[k], cells, term)
        n, su, sv, sz, suu, suv, svv, suz, svz = own
        total = np.zeros_like(own)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                # The neighbour at (+di, +dj) seen from a cell: its u, v are di, dj cells on.
                a, b = di * cell_m, dj * cell_m
                shifted = (
                    n,
                    su + a * n,
                    sv + b * n,
                    sz,
                    suu + 2 * a * su + a * a * n,
                    suv + a * sv + b * su + a * b * n,
                    svv + 2 * b * sv + b * b * n,
                    suz + a * sz,
                    svz + b * sz,
                )
                for k, term in enumerate(shifted):
                    total[k] += np.roll(term, (-di, -dj), axis=(0, 1))
        self.sums = total

    def height(self, points_m: np.ndarray) -> np.ndarray:
        """The plane of each point's cell under it (NaN without samples around)."""
        ij = np.floor(points_m[:, :2] / self.cell_m).astype(np.int64)
        local = ij - self.origin
        inside = np.all((local >= 0) & (local < np.array(self.shape)), axis=1)
        out = np.full(len(points_m), np.nan)
        flat = local[inside, 0] * self.shape[1] + local[inside, 1]
        cells, index = np.unique(flat, return_inverse=True)
        n, su, sv, sz, suu, suv, svv, suz, svz = self.sums.reshape(len(self.sums), -1)[:, cells]
        normal = np.stack(
            [np.stack([n, su, sv], -1), np.stack([su, suu, suv], -1), np.stack([sv, suv, svv], -1)],
            -2,
        )
        rhs = np.stack([sz, suz, svz], -1)
        det = np.linalg.det(normal)
        solvable = (n >= 3) & (det > 1e-6 * self.cell_m**4 * np.maximum(n, 1) ** 3)
        coef = np.zeros((len(cells), 3))
        coef[:, 0] = np.where(n > 0, sz / np.maximum(n, 1), np.nan)  # the mean, by default
        if np.any(solvable):
            coef[solvable] = np.linalg.solve(normal[solvable], rhs[solvable][..., None])[..., 0]
        uv = points_m[inside, :2] - ij[inside] * self.cell_m
        c = coef[index.ravel()]
        out[inside] = c[:, 0] + c[:, 1] * uv[:, 0] + c[:, 2] * uv[:, 1]
        return out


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
