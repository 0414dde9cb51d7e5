"""Point-to-distribution NDT registration (Magnusson 2009); the score in a compiled kernel.

The map is cut into cubic voxels; each voxel with enough points holds the mean and the
(regularised) covariance of its points. A scan is scored by the sum over its points of a
Gaussian-plus-uniform likelihood under the voxels around it (the voxel holding the point and
its six face neighbours, "DIRECT7"); the pose that maximises it is found by Newton's method on
the full score Hessian (Magnusson's eq. 6.12-6.13), with a backtracking line search.

No maintained NDT package for Python fits here (see ``../shared/NOTES.md``), so this is ours.
The score and its derivatives over a scan are :func:`nav_stack.localization.ndt_kernel.ndt_terms`
(Numba), the rest NumPy.
Poses are (R, t): a point p of the scan maps to R p + t in the map frame. Steps are taken in
the tangent space: t += dt, R = R exp([dθ]x).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from nav_stack.geometry import quat_from_rotvec, quat_to_matrix
from nav_stack.localization.ndt_kernel import (
    KEY_BASE,
    KEY_OFFSET,
    NEIGHBOURS,
    group_means,
    group_moments,
    ndt_terms,
    point_keys,
    voxel_groups,
)


def _keys(ijk: np.ndarray) -> np.ndarray:
    shifted = ijk + KEY_OFFSET
    return (shifted[..., 0] * KEY_BASE + shifted[..., 1]) * KEY_BASE + shifted[..., 2]


def voxel_keys(points_m: np.ndarray, voxel_m: float) -> np.ndarray:
    """The key (int64) of the ``voxel_m`` voxel each point (N, 3) lies in."""
    if (
        isinstance(points_m, np.ndarray)
        and points_m.dtype == np.float64
        and points_m.ndim == 2
        and points_m.shape[1] == 3
        and isinstance(voxel_m, float)
    ):
        return point_keys(points_m, voxel_m)  # compiled; float32 points divide in float32
    return _keys(np.floor(points_m / voxel_m).astype(np.int64))


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point per occupied voxel: the centroid of the points in it."""
    if len(points) == 0:
        return points.reshape(0, 3)
    unique, inverse = voxel_inverse(points, voxel_m)
    return group_means(np.ascontiguousarray(points, dtype=float), inverse, len(unique))


def voxel_inverse(points_m: np.ndarray, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(keys, return_inverse=True)`` of the points' voxel keys, the same exactly.

    The voxels are grouped by a hash table (:func:`voxel_groups`); only the distinct keys
    are sorted (by NumPy's sort, the faster).
    """
    _, distinct, group = voxel_groups(voxel_keys(points_m, voxel_m))
    order = np.argsort(distinct)
    rank = np.empty(len(distinct), np.int64)
    rank[order] = np.arange(len(distinct))
    return distinct[order], rank[group]


def voxel_first_points(points_m: np.ndarray, voxel_m: float) -> np.ndarray:
    """Thin a cloud (N, 3) to one point per occupied voxel: the first of its points.

    For sweep-to-sweep ICP, not voxel centroids: each sweep's grid is fixed in its own body
    frame, so a centroid's place depends on where the grid cuts a trunk or a cluster of
    leaves, and that moves with the robot; the pairs then pull part of the way towards the
    grids lining up. Measured on ``sift_icp_ins`` under a dense canopy (seed 0, 0.97 m/s,
    245 sweeps): the registered displacement per sweep was off by +6.6 +- 33 mm with
    centroids, +2.5 +- 18 mm with measured points; the runs' ATE over seeds 0-2 went from
    17 / 23 / 16 cm to 9 / 6 / 14 cm.
    """
    points_m = np.asarray(points_m, dtype=float).reshape(-1, 3)
    return points_m[voxel_first_indices(points_m, voxel_m)]


def voxel_first_indices(points_m: np.ndarray, voxel_m: float) -> np.ndarray:
    """Indices (ascending) of the first point of each occupied voxel of a cloud (N, 3)."""
    if len(points_m) == 0:
        return np.zeros(0, dtype=np.intp)
    keys = voxel_keys(points_m, voxel_m)
    return voxel_groups(keys)[0].astype(np.intp, copy=False)


MAX_LOOKUP_CELLS = 1 << 25
"""Largest dense voxel index an :class:`NdtMap` builds (int32 cells: 128 MiB)."""


@dataclass(frozen=True, eq=False)
class NdtMap:
    """Voxels of a point-cloud map with their Gaussians.

    Attributes:
        voxel_m: Edge of a voxel.
        keys: (V,) sorted voxel keys.
        mean_m: (V, 3) means.
        info: (V, 3, 3) inverse covariances.
        count: (V,) points in each voxel.
    """

    voxel_m: float
    keys: np.ndarray
    mean_m: np.ndarray
    info: np.ndarray
    count: np.ndarray

    @classmethod
    def from_points(cls, points_m: np.ndarray, voxel_m: float = 1.0, min_points: int = 6) -> NdtMap:
        """Build the voxel Gaussians of a map.

        Covariances are regularised as Magnusson does: eigenvalues below 1 % of the largest
        are raised to it (a plane or a line keeps a thin, invertible Gaussian).

        Args:
            points_m: (M, 3) map points.
            voxel_m: Voxel edge.
            min_points: Voxels with fewer points are dropped.
        """
        if voxel_m <= 0:
            raise ValueError(f"voxel_m = {voxel_m}: must be > 0")
        points_m = np.asarray(points_m, dtype=float).reshape(-1, 3)
        unique, inverse = voxel_inverse(points_m, voxel_m)
        counts, sums, second = group_moments(np.ascontiguousarray(points_m), inverse, len(unique))
        keep = counts >= min_points
        n = counts[keep].astype(float)
        mean = sums[keep] / n[:, None]
        cov = second[keep].reshape(-1, 3, 3) / n[:, None, None] - np.einsum(
            "ni,nj->nij", mean, mean
        )
        cov *= (n / (n - 1.0))[:, None, None]
        values, vectors = np.linalg.eigh(cov)
        values = np.maximum(values, np.maximum(0.01 * values[:, 2:3], 1e-6))
        info = np.einsum("nij,nj,nkj->nik", vectors, 1.0 / values, vectors)
        return cls(voxel_m, unique[keep], mean, info, counts[keep])

    def __len__(self) -> int:
        return len(self.keys)

    @functools.cached_property
    def lookup(self) -> tuple[np.ndarray, np.ndarray]:
        """A dense index of the voxels for the compiled score: (grid, lowest voxel ijk).

        ``grid[i, j, k]`` is the voxel at ijk ``lowest + (i, j, k)``, or -1; one empty cell
        pads every side so a neighbour lookup never leaves it. A map whose box would take more
        than :data:`MAX_LOOKUP_CELLS` cells gets an empty grid, and the score searches the
        sorted keys instead (the same pairs, slower).
        """
        ijk = (
            np.stack(
                [
                    self.keys // (KEY_BASE * KEY_BASE),
                    (self.keys // KEY_BASE) % KEY_BASE,
                    self.keys % KEY_BASE,
                ],
                axis=1,
            )
            - KEY_OFFSET
        )
        if len(ijk) == 0:
            return np.full((0, 0, 0), -1, np.int32), np.zeros(3, np.int64)
        lowest = ijk.min(axis=0) - 1
        shape = ijk.max(axis=0) - lowest + 2
        if np.prod(shape.astype(float)) > MAX_LOOKUP_CELLS:
            return np.full((0, 0, 0), -1, np.int32), lowest
        grid = np.full(tuple(shape), -1, np.int32)
        local = ijk - lowest
        grid[local[:, 0], local[:, 1], local[:, 2]] = np.arange(len(ijk), dtype=np.int32)
        return grid, lowest

    def neighbours(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (point index, voxel index) of each point with the voxels around it."""
        ijk = np.floor(points_m / self.voxel_m).astype(np.int64)
        candidates = _keys(ijk[:, None, :] + NEIGHBOURS[None])  # (N, 7)
        pos = np.searchsorted(self.keys, candidates)
        pos = np.minimum(pos, len(self.keys) - 1)
        found = self.keys[pos] == candidates
        point_index = np.broadcast_to(np.arange(len(points_m))[:, None], found.shape)[found]
        return point_index, pos[found]


@dataclass(frozen=True)
class _Evaluation:
    """The score at a pose; the objective adds the prior; derivatives where computed."""

    score: float
    objective: float
    gradient: np.ndarray | None
    hessian: np.ndarray | None
    matched: int


@dataclass(frozen=True)
class NdtResult:
    """The outcome of a registration.

    Attributes:
        rotation: (3, 3) scan-to-map rotation.
        translation_m: (3,) scan-to-map translation.
        score: Likelihood per scan point, summed over the voxels around it: about 1 for a
            point at a voxel mean, 0 for a point far from every voxel.
        iterations: Newton iterations taken.
        converged: Whether the step fell under the tolerance.
        matched_fraction: Fraction of scan points with at least one voxel around them.
    """

    rotation: np.ndarray
    translation_m: np.ndarray
    score: float
    iterations: int
    converged: bool
    matched_fraction: float


class NdtMatcher:
    """Aligns scans to an :class:`NdtMap` by Newton's method on the NDT score.

    Args:
        ndt_map: The map.
        outlier_ratio: Share of points expected not to fit the map (PCL's default 0.55).
        max_iterations: Newton iterations at most.
        step_tolerance: Stop when the step is shorter than this (m, and rad).
        max_step_m: Longest translation step of one iteration.
        max_step_rad: Largest rotation step of one iteration.
    """

    def __init__(
        self,
        ndt_map: NdtMap,
        outlier_ratio: float = 0.55,
        max_iterations: int = 30,
        step_tolerance: float = 1e-4,
        max_step_m: float = 0.5,
        max_step_rad: float = 0.1,
    ) -> None:
        if not 0.0 < outlier_ratio < 1.0:
            raise ValueError(f"outlier_ratio = {outlier_ratio}: must be in (0, 1)")
        self.map = ndt_map
        self.max_iterations = max_iterations
        self.step_tolerance = step_tolerance
        self.max_step_m = max_step_m
        self.max_step_rad = max_step_rad
        # Magnusson's fit of the Gaussian-plus-uniform mixture by one Gaussian (eq. 6.8).
        v = ndt_map.voxel_m
        c1 = 10.0 * (1.0 - outlier_ratio)
        c2 = outlier_ratio / v**3
        d3 = -np.log(c2)
        self.d1 = -np.log(c1 + c2) - d3
        self.d2 = -2.0 * np.log((-np.log(c1 * np.exp(-0.5) + c2) - d3) / self.d1)

    def score_terms(
        self, points_m: np.ndarray, rotation: np.ndarray, translation_m: np.ndarray, order: int
    ) -> tuple[float, np.ndarray, np.ndarray, int]:
        """Objective (to minimise), gradient (6,), Hessian (6, 6), matched points.

        The objective is ``sum d1 exp(-d2/2 q)`` over point-voxel pairs (``d1 < 0``); the
        derivatives are taken in the tangent space at (rotation, translation). ``order`` 0
        skips the derivatives; 1 gives Newton's Hessian when it is positive definite and its
        Gauss-Newton part otherwise; 2 always gives the full Hessian.
        """
        m = self.map
        grid, lowest = m.lookup
        points = np.ascontiguousarray(points_m, dtype=float)
        rest = (
            np.ascontiguousarray(rotation, dtype=float),
            np.ascontiguousarray(translation_m, dtype=float),
            float(m.voxel_m),
            m.keys,
            grid,
            lowest,
            m.mean_m,
            m.info,
            float(self.d1),
            float(self.d2),
            order > 0,
        )
        value, gradient, jcj, curvature, matched = ndt_terms(points, *rest)
        if order == 0:
            return value, gradient, jcj, matched
        hessian = jcj + curvature
        if order == 1 and np.linalg.eigvalsh(hessian)[0] <= 0.0:
            # Far from the optimum the score is not convex: take the positive semi-definite
            # part (Gauss-Newton's), which always gives a descent direction.
            hessian = jcj
        return value, gradient, hessian, matched

    def align(
        self,
        points_m: np.ndarray,
        rotation: np.ndarray,
        translation_m: np.ndarray,
        prior_weight: np.ndarray | None = None,
    ) -> NdtResult:
        """Register a scan, starting from an initial guess.

        Args:
            points_m: (N, 3) scan points in the sensor (or body) frame.
            rotation: (3, 3) initial scan-to-map rotation.
            translation_m: (3,) initial translation.
            prior_weight: Optional (6,) weights of a quadratic pull back to the initial guess
                (translation in 1/m², rotation in 1/rad²), e.g. to hold z, roll and pitch
                that a trellis map constrains weakly.

        Returns:
            The aligned pose and how well it fits.
        """
        rotation = np.array(rotation, dtype=float)
        translation = np.array(translation_m, dtype=float)
        start_r, start_t = rotation.copy(), translation.copy()
        prior = np.zeros(6) if prior_weight is None else np.asarray(prior_weight, dtype=float)

        def prior_offset(r: np.ndarray, t: np.ndarray) -> np.ndarray:
            rot = start_r.T @ r
            angle = np.arccos(np.clip(0.5 * (np.trace(rot) - 1.0), -1.0, 1.0))
            axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
            theta = axis * (0.5 * angle / np.sin(angle)) if angle > 1e-9 else 0.5 * axis
            return np.concatenate([t - start_t, theta])

        def evaluate(r: np.ndarray, t: np.ndarray, order: int) -> _Evaluation:
            score, gradient, hessian, matched = self.score_terms(points_m, r, t, order)
            off = prior_offset(r, t)
            return _Evaluation(
                score,
                score + 0.5 * float(off @ (prior * off)),
                gradient + prior * off if order else None,
                hessian + np.diag(prior) if order else None,
                matched,
            )

        converged = False
        iterations = 0
        # Each accepted full step was evaluated with its derivatives (the next iteration's);
        # backtracked ones are not, and the next iteration computes them.
        here = evaluate(rotation, translation, 1)
        for iteration in range(1, self.max_iterations + 1):
            iterations = iteration
            if here.gradient is None:
                here = evaluate(rotation, translation, 1)
            gradient, hessian = here.gradient, here.hessian
            assert gradient is not None and hessian is not None
            if not np.any(hessian):
                break  # no scan point near any voxel: nothing to align on
            hessian = hessian + 1e-9 * np.trace(hessian) * np.eye(6)
            step = -np.linalg.solve(hessian, gradient)
            # Never more than max_step_m / max_step_rad at once (the model is local).
            scale = max(
                np.linalg.norm(step[:3]) / self.max_step_m,
                np.linalg.norm(step[3:]) / self.max_step_rad,
                1.0,
            )
            step = step / scale
            alpha, accepted = 1.0, False
            while alpha > 1e-3:
                r_new = rotation @ quat_to_matrix(quat_from_rotvec(alpha * step[3:]))
                t_new = translation + alpha * step[:3]
                trial = evaluate(r_new, t_new, 1 if alpha == 1.0 else 0)
                if trial.objective <= here.objective + 1e-4 * alpha * float(gradient @ step):
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                converged = True  # no descent left along Newton's direction: at a minimum
                break
            rotation, translation, here = r_new, t_new, trial
            if np.linalg.norm(alpha * step) < self.step_tolerance:
                converged = True
                break
        final, matched = here.score, here.matched
        n = max(len(points_m), 1)
        return NdtResult(
            rotation,
            translation,
            float(final / (self.d1 * n)),
            iterations,
            converged,
            matched / n,
        )
