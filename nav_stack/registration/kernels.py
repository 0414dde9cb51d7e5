"""The registration's compiled loops (Numba): nearest distances, and the SIFT keypoints' sums.

Each is the NumPy or SciPy it replaced, to the bit (``tests/nav/test_registration.py``).

Nearest distances: SAC-IA scores each of its thousand sampled motions by the distance of
every moved source keypoint to its nearest target keypoint: some 150,000 queries against a
few hundred points a registration, which SciPy's k-d tree answered in about half of SAC-IA's
time. Here the points sit in a grid of vertical columns and each query looks through the
rings of columns around its own until no point farther out can be nearer. Every distance is
the one ``cKDTree.query`` returns: both sum the squared differences as
``(dx^2 + dy^2) + dz^2`` and take its square root.

The keypoints' sums (:func:`nav_stack.registration.features.sift_keypoints`): each scale's
Gaussian-weighted sums over a cloud's neighbour pairs, added in the order ``np.bincount``
adds them (every pair by its first point, then every pair by its second), and each point's
largest and smallest DoG among its neighbours, where ``np.maximum.at`` and ``np.minimum.at``
over both directions of every pair took a third of the keypoints' time.
"""

from __future__ import annotations

import math

import numba
import numpy as np

POINTS_PER_COLUMN = 4.0
"""The grid's columns are sized to hold about this many points each on average (the points'
horizontal bounding box shared out): few enough to scan, big enough that a query far from
every point crosses few empty rings."""


def nearest_distances(queries_m: np.ndarray, points_m: np.ndarray) -> np.ndarray:
    """The distance (Q,) from each query (Q, 3) to its nearest point (P, 3); inf if P = 0."""
    queries = np.ascontiguousarray(queries_m, dtype=float).reshape(-1, 3)
    points = np.ascontiguousarray(points_m, dtype=float).reshape(-1, 3)
    if len(points) == 0:
        return np.full(len(queries), np.inf)
    span = np.ptp(points[:, :2], axis=0)
    area = max(float(span[0] * span[1]), float(np.max(span)) ** 2 / len(points), 1e-6)
    column_m = math.sqrt(POINTS_PER_COLUMN * area / len(points))
    return _nearest(queries, points, column_m)


@numba.njit(cache=True, nogil=True)
def _nearest(queries: np.ndarray, points: np.ndarray, column_m: float) -> np.ndarray:
    """:func:`nearest_distances` with columns ``column_m`` wide."""
    n = len(points)
    x_low, y_low = points[:, 0].min(), points[:, 1].min()
    nx = int((points[:, 0].max() - x_low) / column_m) + 1
    ny = int((points[:, 1].max() - y_low) / column_m) + 1
    column = np.empty(n, np.int64)
    start = np.zeros(nx * ny + 1, np.int64)
    for i in range(n):
        cx = min(int((points[i, 0] - x_low) / column_m), nx - 1)
        cy = min(int((points[i, 1] - y_low) / column_m), ny - 1)
        column[i] = cx * ny + cy
        start[column[i] + 1] += 1
    start = np.cumsum(start)
    fill = start[:-1].copy()
    px, py, pz = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        j = fill[column[i]]
        fill[column[i]] += 1
        px[j], py[j], pz[j] = points[i, 0], points[i, 1], points[i, 2]
    out = np.empty(len(queries))
    for q in range(len(queries)):
        x, y, z = queries[q, 0], queries[q, 1], queries[q, 2]
        qx = math.floor((x - x_low) / column_m)
        qy = math.floor((y - y_low) / column_m)
        # Ring k: the columns k away (Chebyshev) from the query's; the first meets the grid.
        k = max(-qx, qx - (nx - 1), -qy, qy - (ny - 1), 0)
        best = np.inf
        while True:
            x0, x1 = max(qx - k, 0), min(qx + k, nx - 1)
            y0, y1 = max(qy - k, 0), min(qy + k, ny - 1)
            for gx in range(x0, x1 + 1):
                side = gx == qx - k or gx == qx + k
                gy = y0
                while gy <= y1:
                    if side or gy == qy - k or gy == qy + k:
                        c = gx * ny + gy
                        for j in range(start[c], start[c + 1]):
                            dx, dy, dz = x - px[j], y - py[j], z - pz[j]
                            squared = (dx * dx + dy * dy) + dz * dz
                            if squared < best:
                                best = squared
                        gy += 1
                    else:  # inside the ring: on to its far edge
                        gy = qy + k if qy + k <= y1 else y1 + 1
            # Columns past ring k are at least k columns away from the query horizontally.
            reach = k * column_m
            whole = x0 == 0 and y0 == 0 and x1 == nx - 1 and y1 == ny - 1
            if best <= reach * reach or whole:
                break
            k += 1
        out[q] = math.sqrt(best)
    return out


@numba.njit(cache=True, nogil=True)
def smoothed_heights(
    first: np.ndarray, second: np.ndarray, weights: np.ndarray, height: np.ndarray
) -> np.ndarray:
    """(S, N) the heights smoothed at each scale by its pair weights ``weights`` (S, P).

    Each point's weighted mean over itself (weight 1) and its pair partners: ``(h_i + sum w
    h_j) / (1 + sum w)``, the pairs ``first[k]``-``second[k]`` counted in both directions.
    """
    n = len(height)
    out = np.empty((len(weights), n))
    for s in range(len(weights)):
        total = np.zeros(n)
        weighted = np.zeros(n)
        for k in range(len(first)):
            w = weights[s, k]
            total[first[k]] += w
            weighted[first[k]] += w * height[second[k]]
        for k in range(len(first)):
            w = weights[s, k]
            total[second[k]] += w
            weighted[second[k]] += w * height[first[k]]
        for i in range(n):
            out[s, i] = (height[i] + weighted[i]) / (1.0 + total[i])
    return out


@numba.njit(cache=True, nogil=True)
def neighbour_extremes(
    first: np.ndarray,
    second: np.ndarray,
    squared_m2: np.ndarray,
    within_m2: float,
    high: np.ndarray,
    low: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Each point's largest ``high`` and smallest ``low`` over itself and its partners.

    The partners: the pairs ``first[k]``-``second[k]`` whose squared distance ``squared_m2``
    is within ``within_m2``, both directions.
    """
    around_max = high.copy()
    around_min = low.copy()
    for k in range(len(first)):
        if squared_m2[k] <= within_m2:
            i, j = first[k], second[k]
            around_max[i] = max(around_max[i], high[j])
            around_max[j] = max(around_max[j], high[i])
            around_min[i] = min(around_min[i], low[j])
            around_min[j] = min(around_min[j], low[i])
    return around_max, around_min


@numba.njit(cache=True, nogil=True)
def spfh_counts(
    points_m: np.ndarray, normal: np.ndarray, first: np.ndarray, second: np.ndarray, bins: int
) -> np.ndarray:
    """(N, 3 bins) each point's SPFH bin counts over its pairs (both directions).

    :func:`nav_stack.registration.features._spfh`'s angles, each product and sum as NumPy
    made it: the norms sum ``(x0^2 + x1^2) + x2^2``, the three-term ``einsum`` dot products
    ``(x0 y0 + x2 y2) + x1 y1``, and the bins are truncated and clipped as ``astype(int)``
    and ``np.clip`` do.
    """
    counts = np.zeros((len(points_m), 3 * bins), np.int64)
    for k in range(len(first)):
        a, b = first[k], second[k]
        d0 = points_m[b, 0] - points_m[a, 0]
        d1 = points_m[b, 1] - points_m[a, 1]
        d2 = points_m[b, 2] - points_m[a, 2]
        length = max(math.sqrt((d0 * d0 + d1 * d1) + d2 * d2), 1e-12)
        d0, d1, d2 = d0 / length, d1 / length, d2 / length
        for direction in range(2):
            if direction == 1:
                a, b = b, a
                d0, d1, d2 = -d0, -d1, -d2
            u0, u1, u2 = normal[a, 0], normal[a, 1], normal[a, 2]
            v0 = u1 * d2 - u2 * d1
            v1 = u2 * d0 - u0 * d2
            v2 = u0 * d1 - u1 * d0
            v_length = max(math.sqrt((v0 * v0 + v1 * v1) + v2 * v2), 1e-12)
            v0, v1, v2 = v0 / v_length, v1 / v_length, v2 / v_length
            w0 = u1 * v2 - u2 * v1
            w1 = u2 * v0 - u0 * v2
            w2 = u0 * v1 - u1 * v0
            n0, n1, n2 = normal[b, 0], normal[b, 1], normal[b, 2]
            alpha = (v0 * n0 + v2 * n2) + v1 * n1
            phi = (u0 * d0 + u2 * d2) + u1 * d1
            theta = math.atan2((w0 * n0 + w2 * n2) + w1 * n1, (u0 * n0 + u2 * n2) + u1 * n1)
            counts[a, min(max(int((alpha + 1.0) * 0.5 * bins), 0), bins - 1)] += 1
            counts[a, bins + min(max(int((phi + 1.0) * 0.5 * bins), 0), bins - 1)] += 1
            cell = int((theta + np.pi) / (2 * np.pi) * bins)
            counts[a, 2 * bins + min(max(cell, 0), bins - 1)] += 1
    return counts
