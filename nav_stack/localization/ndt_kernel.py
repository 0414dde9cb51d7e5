"""NDT's score, gradient and Hessian over a scan, compiled with Numba.

The score is a sum over point-voxel pairs of small (3-vector, 3x3, 6x6) products. NumPy
spends its time on the temporaries of each step (about 5 ms per evaluation for a 1,300-point
C16 scan, 33 ms per match with the line search), a compiled loop over the points does the same
arithmetic without them. Numba is the compiler: the kernels stay Python a reader can check
against Magnusson's equations, run without the GIL, and are cached on disk after the first
compilation (``cache=True``: a few seconds once per machine, then a file read).

The arithmetic is the NumPy implementation's it replaced (kept as the reference in
``tests/nav/test_ndt.py``); the two agree to rounding (a test holds them to 1e-9 relative).

Grouping a cloud's points by voxel (:func:`voxel_groups`, :func:`group_means`), which every
sweep of the NDT, SIFT-ICP and LIO-SAM localizers goes through, is here too: a hash table
instead of ``np.unique``'s sorts, the same to the bit (``tests/nav/test_ndt.py``).
"""

from __future__ import annotations

import numba
import numpy as np

KEY_OFFSET = 1 << 20
"""Voxel indices are shifted by this before they are packed into one int64 key."""
KEY_BASE = 1 << 21
"""Each shifted index takes this many values in a key (21 bits)."""
NEIGHBOURS = np.array(
    [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
    dtype=np.int64,
)
"""The voxel holding a point and its six face neighbours (DIRECT7), in pairing order."""


@numba.njit(cache=True, nogil=True)
def _key(i: int, j: int, k: int) -> int:
    return ((i + KEY_OFFSET) * KEY_BASE + (j + KEY_OFFSET)) * KEY_BASE + (k + KEY_OFFSET)


@numba.njit(cache=True, nogil=True)
def _search(keys: np.ndarray, i: int, j: int, k: int) -> int:
    """Index of the voxel at (i, j, k) in the sorted ``keys``, -1 if the map has none there."""
    key = _key(i, j, k)
    pos = np.searchsorted(keys, key)
    if pos < len(keys) and keys[pos] == key:
        return int(pos)
    return -1


@numba.njit(cache=True, nogil=True)
def ndt_terms(
    points_m: np.ndarray,
    rotation: np.ndarray,
    translation_m: np.ndarray,
    voxel_m: float,
    keys: np.ndarray,
    grid: np.ndarray,
    lowest: np.ndarray,
    mean_m: np.ndarray,
    info: np.ndarray,
    d1: float,
    d2: float,
    derivatives: bool,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, int]:
    """Objective, gradient, J^T C J part and curvature part of the Hessian, matched points.

    Each point is paired with the voxel holding it and its six face neighbours (DIRECT7), in
    the order of :data:`NEIGHBOURS`, looked up in the dense ``grid`` (cells from ``lowest``),
    or by a binary search of the sorted ``keys`` where the grid is empty. Without
    ``derivatives`` only the objective and the matched count are computed (the arrays are
    zeros).
    """
    offsets = NEIGHBOURS
    value = 0.0
    matched = 0
    gradient = np.zeros(6)
    jcj = np.zeros((6, 6))
    curvature = np.zeros((6, 6))
    second = np.zeros((3, 3))
    aj = np.empty(6)
    k = np.empty((3, 3))
    ck = np.empty((3, 3))
    r_ = rotation
    dense = grid.size > 0
    shape0, shape1, shape2 = grid.shape
    for n in range(points_m.shape[0]):
        # Scalars, not small arrays, for what each pair computes: they stay in registers.
        p0, p1, p2 = points_m[n, 0], points_m[n, 1], points_m[n, 2]
        x0 = r_[0, 0] * p0 + r_[0, 1] * p1 + r_[0, 2] * p2 + translation_m[0]
        x1 = r_[1, 0] * p0 + r_[1, 1] * p1 + r_[1, 2] * p2 + translation_m[1]
        x2 = r_[2, 0] * p0 + r_[2, 1] * p1 + r_[2, 2] * p2 + translation_m[2]
        ci = int(np.floor(x0 / voxel_m))
        cj = int(np.floor(x1 / voxel_m))
        ck_ = int(np.floor(x2 / voxel_m))
        found_any = False
        for o in range(7):
            i, j, m = ci + offsets[o, 0], cj + offsets[o, 1], ck_ + offsets[o, 2]
            if dense:
                gi, gj, gk = i - lowest[0], j - lowest[1], m - lowest[2]
                inside = 0 <= gi < shape0 and 0 <= gj < shape1 and 0 <= gk < shape2
                v = grid[gi, gj, gk] if inside else -1
            else:
                v = _search(keys, i, j, m)
            if v < 0:
                continue
            found_any = True
            e0 = x0 - mean_m[v, 0]
            e1 = x1 - mean_m[v, 1]
            e2 = x2 - mean_m[v, 2]
            # a = d^T C (the residual through the voxel's information).
            a0 = e0 * info[v, 0, 0] + e1 * info[v, 1, 0] + e2 * info[v, 2, 0]
            a1 = e0 * info[v, 0, 1] + e1 * info[v, 1, 1] + e2 * info[v, 2, 1]
            a2 = e0 * info[v, 0, 2] + e1 * info[v, 1, 2] + e2 * info[v, 2, 2]
            q = a0 * e0 + a1 * e1 + a2 * e2
            e = np.exp(-0.5 * d2 * q)
            value += d1 * e
            if not derivatives:
                continue
            w = -d1 * d2 * e
            # b = R^T a: the residual direction in the scan frame.
            b0 = a0 * r_[0, 0] + a1 * r_[1, 0] + a2 * r_[2, 0]
            b1 = a0 * r_[0, 1] + a1 * r_[1, 1] + a2 * r_[2, 1]
            b2 = a0 * r_[0, 2] + a1 * r_[1, 2] + a2 * r_[2, 2]
            aj[0], aj[1], aj[2] = a0, a1, a2
            aj[3] = p1 * b2 - p2 * b1
            aj[4] = p2 * b0 - p0 * b2
            aj[5] = p0 * b1 - p1 * b0
            for r in range(6):
                gradient[r] += w * aj[r]
            # K = -R [p]x; the columns of [p]x are (0, p2, -p1), (-p2, 0, p0), (p1, -p0, 0).
            for r in range(3):
                k[r, 0] = r_[r, 2] * p1 - r_[r, 1] * p2
                k[r, 1] = r_[r, 0] * p2 - r_[r, 2] * p0
                k[r, 2] = r_[r, 1] * p0 - r_[r, 0] * p1
            for r in range(3):
                for c in range(3):
                    ck[r, c] = (
                        info[v, r, 0] * k[0, c] + info[v, r, 1] * k[1, c] + info[v, r, 2] * k[2, c]
                    )
            for r in range(3):
                for c in range(3):
                    jcj[r, c] += w * info[v, r, c]
                    jcj[r, 3 + c] += w * ck[r, c]
                    ktck = k[0, r] * ck[0, c] + k[1, r] * ck[1, c] + k[2, r] * ck[2, c]
                    jcj[3 + r, 3 + c] += w * ktck
            # (e_i x b) . (e_j x p) = (b . p) delta_ij - p_i b_j.
            bp = b0 * p0 + b1 * p1 + b2 * p2
            second[0, 0] -= w * (bp - p0 * b0)
            second[0, 1] -= w * (-p0 * b1)
            second[0, 2] -= w * (-p0 * b2)
            second[1, 0] -= w * (-p1 * b0)
            second[1, 1] -= w * (bp - p1 * b1)
            second[1, 2] -= w * (-p1 * b2)
            second[2, 0] -= w * (-p2 * b0)
            second[2, 1] -= w * (-p2 * b1)
            second[2, 2] -= w * (bp - p2 * b2)
            wd = -d2 * w
            for r in range(6):
                for c in range(r, 6):
                    curvature[r, c] += wd * aj[r] * aj[c]
        if found_any:
            matched += 1
    if derivatives:
        for r in range(6):
            for s in range(r + 1, 6):
                curvature[s, r] = curvature[r, s]
        for r in range(3):
            for s in range(3):
                jcj[3 + s, r] = jcj[r, 3 + s]
                curvature[3 + r, 3 + s] += 0.5 * (second[r, s] + second[s, r])
    return value, gradient, jcj, curvature, matched


_FIBONACCI = np.uint64(0x9E3779B97F4A7C15)


@numba.njit(cache=True, nogil=True)
def voxel_groups(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group points by voxel key in one pass (an open-addressing hash table).

    Returns, for the ``keys`` (N,) of N points: the index of the first point of each
    distinct key, ascending (what ``np.unique(keys, return_index=True)`` gives, sorted), the
    distinct keys in that order, and each point's group (0 .. G-1, the order of the first
    indices). ``np.unique`` sorts the N keys (with ``return_index`` by a stable sort): for
    a 24,000-point cloud the first points of its voxels took 1.7 ms that way and 0.15 ms here,
    its centroids 0.63 and 0.34-0.51 ms (:func:`nav_stack.localization.ndt.voxel_downsample`
    still sorts the distinct keys, with NumPy's faster sort; so does the map's build).
    """
    n = len(keys)
    bits = 1
    while (1 << bits) < 2 * n:
        bits += 1
    mask = (1 << bits) - 1
    slot_group = np.full(1 << bits, -1, np.int64)
    first = np.empty(n, np.int64)
    distinct = np.empty(n, np.int64)
    group = np.empty(n, np.int64)
    g = 0
    for i in range(n):
        key = keys[i]
        slot = np.int64((np.uint64(key) * _FIBONACCI) >> np.uint64(64 - bits))
        while True:
            found = slot_group[slot]
            if found < 0:
                slot_group[slot] = g
                first[g] = i
                distinct[g] = key
                group[i] = g
                g += 1
                break
            if distinct[found] == key:
                group[i] = found
                break
            slot = (slot + 1) & mask
    return first[:g], distinct[:g], group


@numba.njit(cache=True, nogil=True)
def group_means(points: np.ndarray, inverse: np.ndarray, n_groups: int) -> np.ndarray:
    """The mean of each group's points (``inverse``: each point's group, 0 .. n_groups-1).

    The same to the bit as ``np.bincount(inverse, weights=points[:, k]) / counts`` a
    coordinate: each sum is accumulated in the points' order, as ``bincount`` does.
    """
    sums = np.zeros((n_groups, 3))
    counts = np.zeros(n_groups, np.int64)
    for i in range(len(inverse)):
        r = inverse[i]
        counts[r] += 1
        for k in range(3):
            sums[r, k] += points[i, k]
    for r in range(n_groups):
        for k in range(3):
            sums[r, k] /= counts[r]
    return sums


@numba.njit(cache=True, nogil=True)
def group_moments(
    points: np.ndarray, inverse: np.ndarray, n_groups: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each group's point count, coordinate sums (G, 3) and sums of products (G, 9).

    ``second[g, 3 * i + j]`` is the sum of ``x_i * x_j`` over the group's points. The same to
    the bit as ``np.bincount(inverse, weights=...)`` of each coordinate and each product
    (what :meth:`nav_stack.localization.ndt.NdtMap.from_points` did, in 13 passes over the
    points and a (N, 3, 3) temporary): every sum is accumulated in the points' order.
    """
    counts = np.zeros(n_groups, np.int64)
    sums = np.zeros((n_groups, 3))
    second = np.zeros((n_groups, 9))
    for n in range(len(inverse)):
        g = inverse[n]
        counts[g] += 1
        for i in range(3):
            x = points[n, i]
            sums[g, i] += x
            for j in range(3):
                second[g, 3 * i + j] += x * points[n, j]
    return counts, sums, second


@numba.njit(cache=True, nogil=True)
def point_keys(points_m: np.ndarray, voxel_m: float) -> np.ndarray:
    """The packed key of the ``voxel_m`` voxel each point (N, 3), float64, lies in.

    ``np.floor(points_m / voxel_m)`` made integers and packed as
    :func:`nav_stack.localization.ndt._keys` packs them, the same to the bit, in one pass
    instead of five temporaries (a 23,600-point sweep: 0.4 ms in NumPy).
    """
    out = np.empty(points_m.shape[0], np.int64)
    for n in range(points_m.shape[0]):
        i = np.int64(np.floor(points_m[n, 0] / voxel_m)) + KEY_OFFSET
        j = np.int64(np.floor(points_m[n, 1] / voxel_m)) + KEY_OFFSET
        k = np.int64(np.floor(points_m[n, 2] / voxel_m)) + KEY_OFFSET
        out[n] = (i * KEY_BASE + j) * KEY_BASE + k
    return out
