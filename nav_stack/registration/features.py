"""3D SIFT keypoints and FPFH descriptors on point clouds, as PCL computes them.

- :func:`sift_keypoints`: PCL's ``SIFTKeypoint`` on a cloud without intensity takes a
  scalar field of the points (the height z: PCL's ``PointXYZ`` specialisation), smooths it
  with Gaussians of growing scale over each point's neighbourhood, and keeps the points where
  the difference of two consecutive smoothings (DoG) is an extremum among the neighbours at
  that scale and the scales above and below it, with a minimum contrast. As in PCL, each
  octave works on the cloud thinned to a voxel of the octave's base scale.
- :func:`fpfh`: Fast Point Feature Histograms (Rusu, Blodow and Beetz, ICRA 2009): for each
  point and each neighbour within ``radius``, the Darboux-frame angles (alpha, phi, theta)
  between their normals, binned into 11 bins each (SPFH, 33 values); the FPFH of a point is
  its SPFH plus its neighbours' SPFHs weighted by 1/distance, over their number.

Normals come from the principal axes of each point's neighbourhood (the smallest
eigenvector), oriented towards the sensor at the origin. Every neighbourhood sum is a
product with a sparse adjacency matrix (SciPy), so nothing loops over points in Python.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from nav_stack.localization.ndt import voxel_first_indices
from nav_stack.registration.kernels import neighbour_extremes, smoothed_heights, spfh_counts

BINS = 11
"""Bins per angle of a point feature histogram (PCL's FPFH: 3 x 11 = 33)."""


def _adjacency(
    tree: cKDTree, radius_m: float, weights: str = "ones", sigma_m: float = 1.0
) -> tuple[sparse.csr_matrix, np.ndarray]:
    """Symmetric neighbour matrix within ``radius_m`` (no diagonal) and its pairs (P, 2).

    ``weights``: ``"ones"``, ``"gauss"`` (exp(-d^2 / 2 sigma^2)) or ``"inverse"`` (1 / d).
    """
    pairs = tree.query_pairs(radius_m, output_type="ndarray")
    n = tree.n
    if len(pairs) == 0:
        return sparse.csr_matrix((n, n)), pairs
    i, j = pairs[:, 0], pairs[:, 1]
    if weights == "ones":
        w = np.ones(len(pairs))
    else:
        d = np.linalg.norm(tree.data[i] - tree.data[j], axis=1)
        w = np.exp(-0.5 * (d / sigma_m) ** 2) if weights == "gauss" else 1.0 / np.maximum(d, 1e-6)
    rows, cols = np.concatenate([i, j]), np.concatenate([j, i])
    return sparse.csr_matrix((np.concatenate([w, w]), (rows, cols)), shape=(n, n)), pairs


def normals(points_m: np.ndarray, radius_m: float, tree: cKDTree | None = None) -> np.ndarray:
    """Unit normals (N, 3): the least-variance axis of each point's neighbours within radius.

    A point's neighbourhood includes itself; points with fewer than three get the direction
    towards the sensor. Each normal is flipped to face the sensor at the origin.
    """
    tree = cKDTree(points_m) if tree is None else tree
    adjacency, _ = _adjacency(tree, radius_m)
    adjacency = adjacency + sparse.identity(len(points_m), format="csr")
    count = np.asarray(adjacency.sum(axis=1)).ravel()
    mean = (adjacency @ points_m) / count[:, None]
    outer = (points_m[:, :, None] * points_m[:, None, :]).reshape(-1, 9)
    covariance = (adjacency @ outer).reshape(-1, 3, 3) / count[:, None, None]
    covariance -= mean[:, :, None] * mean[:, None, :]
    _, vectors = np.linalg.eigh(covariance)
    out = vectors[:, :, 0]
    towards = -points_m / np.maximum(np.linalg.norm(points_m, axis=1, keepdims=True), 1e-12)
    few = count < 3
    out[few] = towards[few]
    flip = np.einsum("ij,ij->i", out, towards) < 0.0
    out[flip] *= -1.0
    return np.asarray(out)


def sift_keypoints(
    points_m: np.ndarray,
    min_scale_m: float = 0.2,
    n_octaves: int = 3,
    scales_per_octave: int = 3,
    min_contrast_m: float = 0.1,
) -> np.ndarray:
    """Indices into ``points_m`` of its 3D SIFT keypoints (PCL ``SIFTKeypoint``, z field).

    Per octave (base scale ``min_scale_m * 2^octave``) the cloud is thinned to one point per
    voxel of the base scale, and the height is smoothed by Gaussians of ``scales_per_octave
    + 3`` scales (truncated at two standard deviations); a point whose DoG is the largest (or
    smallest) among its neighbours within two standard deviations at its own scale and the
    two around it, and at least ``min_contrast_m`` of height, is a keypoint.

    Args:
        points_m: (N, 3) the cloud.
        min_scale_m: The first octave's base standard deviation.
        n_octaves: Octaves of scale (each doubles it).
        scales_per_octave: DoG scales tested per octave.
        min_contrast_m: Smallest |DoG| of a keypoint, metres of height.
    """
    found: list[np.ndarray] = []
    for octave in range(n_octaves):
        base_m = min_scale_m * 2.0**octave
        subset = voxel_first_indices(points_m, base_m)
        if len(subset) < 10:
            continue
        cloud = points_m[subset]
        height = cloud[:, 2]
        sigmas = base_m * 2.0 ** (np.arange(scales_per_octave + 3) / scales_per_octave)
        # One neighbour search per octave, at the largest scale's reach; each scale keeps
        # the pairs within its own (both directions of each pair).
        pairs = cKDTree(cloud).query_pairs(2.0 * sigmas[-1], output_type="ndarray")
        first, second = np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])
        # Each pair's squared distance and weights once, for both of its directions.
        gap = cloud[first] - cloud[second]
        squared = gap[:, 0] ** 2 + gap[:, 1] ** 2 + gap[:, 2] ** 2
        weights = np.array(
            [np.exp(-0.5 * squared / sigma**2) * (squared <= 4.0 * sigma**2) for sigma in sigmas]
        ).reshape(len(sigmas), len(pairs))
        smoothed = smoothed_heights(first, second, weights, height)
        dog = np.diff(smoothed, axis=0)  # (scales_per_octave + 2, N)
        for s in range(1, len(dog) - 1):
            value = dog[s]
            around_max, around_min = neighbour_extremes(
                first,
                second,
                squared,
                4.0 * sigmas[s] ** 2,
                dog[s - 1 : s + 2].max(axis=0),
                dog[s - 1 : s + 2].min(axis=0),
            )
            peak = (value > 0.0) & (value >= around_max)
            pit = (value < 0.0) & (value <= around_min)
            keep = (np.abs(value) >= min_contrast_m) & (peak | pit)
            found.append(subset[keep])
    if not found:
        return np.zeros(0, dtype=int)
    return np.unique(np.concatenate(found))


def _spfh(points_m: np.ndarray, normal: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """SPFH (N, 33) of each point over its neighbour pairs (both directions), in percent.

    The bin counts of the pairs' three angles (:func:`~nav_stack.registration.kernels.
    spfh_counts`), each point's counts over its pairs shared out.
    """
    n = len(points_m)
    if len(pairs) == 0:
        return np.zeros((n, 3 * BINS))
    histograms = spfh_counts(
        np.ascontiguousarray(points_m, dtype=float),
        np.ascontiguousarray(normal, dtype=float),
        np.ascontiguousarray(pairs[:, 0]),
        np.ascontiguousarray(pairs[:, 1]),
        BINS,
    ).astype(float)
    counts = histograms[:, :BINS].sum(axis=1, keepdims=True)
    return 100.0 * histograms / np.maximum(counts, 1.0)


def fpfh(
    points_m: np.ndarray,
    normal: np.ndarray,
    radius_m: float,
    at: np.ndarray | None = None,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """FPFH descriptors (K, 33) of the points ``at`` (indices; default all).

    Each point's SPFH over its neighbours within ``radius_m``, then its FPFH: the SPFH plus
    the mean over its neighbours of their SPFHs weighted by 1 / distance (PCL's weighting).
    """
    tree = cKDTree(points_m) if tree is None else tree
    inverse, pairs = _adjacency(tree, radius_m, "inverse")
    spfh = _spfh(points_m, normal, pairs)
    index = np.arange(len(points_m)) if at is None else np.asarray(at, dtype=int)
    rows = inverse[index]
    count = np.maximum(np.diff(rows.indptr), 1)
    return np.asarray(spfh[index] + (rows @ spfh) / count[:, None])
