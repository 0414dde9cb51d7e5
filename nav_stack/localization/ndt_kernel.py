"""NDT's score, gradient and Hessian over a scan, compiled with Numba.

The score is a sum over point-voxel pairs of small (3-vector, 3x3, 6x6) products. NumPy
spends its time on the temporaries of each step (about 5 ms per evaluation for a 1,300-point
C16 scan, 33 ms per match with the line search), a compiled loop over the points does the same
arithmetic without them. Numba is the compiler: the kernels stay Python a reader can check
against Magnusson's equations, run without the GIL, and are cached on disk after the first
compilation (``cache=True``: a few seconds once per machine, then a file read).

The arithmetic is the NumPy implementation's it replaced (kept as the reference in
``tests/nav/test_ndt.py``); the two agree to rounding (a test holds them to 1e-9 relative).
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
def _find(keys: np.ndarray, grid: np.ndarray, lowest: np.ndarray, i: int, j: int, k: int) -> int:
    """Index of the voxel at (i, j, k), -1 if the map has none there.

    From the dense ``grid`` (cells from ``lowest``) when there is one, else by a binary search
    of the sorted ``keys``.
    """
    if grid.size > 0:
        a, b, c = i - lowest[0], j - lowest[1], k - lowest[2]
        if 0 <= a < grid.shape[0] and 0 <= b < grid.shape[1] and 0 <= c < grid.shape[2]:
            return grid[a, b, c]
        return -1
    key = _key(i, j, k)
    pos = np.searchsorted(keys, key)
    if pos < len(keys) and keys[pos] == key:
        return pos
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
    the order of :data:`NEIGHBOURS`, looked up in ``grid`` (an empty one: in ``keys``).
    Without ``derivatives`` only the objective and the matched count are computed (the arrays
    are zeros).
    """
    offsets = NEIGHBOURS
    value = 0.0
    matched = 0
    gradient = np.zeros(6)
    jcj = np.zeros((6, 6))
    curvature = np.zeros((6, 6))
    second = np.zeros((3, 3))
    x = np.empty(3)
    d = np.empty(3)
    a = np.empty(3)
    b = np.empty(3)
    aj = np.empty(6)
    k = np.empty((3, 3))
    ck = np.empty((3, 3))
    for n in range(points_m.shape[0]):
        p0, p1, p2 = points_m[n, 0], points_m[n, 1], points_m[n, 2]
        for r in range(3):
            rp = rotation[r, 0] * p0 + rotation[r, 1] * p1 + rotation[r, 2] * p2
            x[r] = rp + translation_m[r]
        ci = int(np.floor(x[0] / voxel_m))
        cj = int(np.floor(x[1] / voxel_m))
        ck_ = int(np.floor(x[2] / voxel_m))
        found_any = False
        for o in range(7):
            v = _find(
                keys, grid, lowest, ci + offsets[o, 0], cj + offsets[o, 1], ck_ + offsets[o, 2]
            )
            if v < 0:
                continue
            found_any = True
            c = info[v]
            for r in range(3):
                d[r] = x[r] - mean_m[v, r]
            for r in range(3):
                a[r] = d[0] * c[0, r] + d[1] * c[1, r] + d[2] * c[2, r]
            q = a[0] * d[0] + a[1] * d[1] + a[2] * d[2]
            e = np.exp(-0.5 * d2 * q)
            value += d1 * e
            if not derivatives:
                continue
            w = -d1 * d2 * e
            for r in range(3):
                b[r] = a[0] * rotation[0, r] + a[1] * rotation[1, r] + a[2] * rotation[2, r]
            aj[0], aj[1], aj[2] = a[0], a[1], a[2]
            aj[3] = p1 * b[2] - p2 * b[1]
            aj[4] = p2 * b[0] - p0 * b[2]
            aj[5] = p0 * b[1] - p1 * b[0]
            for r in range(6):
                gradient[r] += w * aj[r]
            # K = -R [p]x; the columns of [p]x are (0, p2, -p1), (-p2, 0, p0), (p1, -p0, 0).
            for r in range(3):
                k[r, 0] = rotation[r, 2] * p1 - rotation[r, 1] * p2
                k[r, 1] = rotation[r, 0] * p2 - rotation[r, 2] * p0
                k[r, 2] = rotation[r, 1] * p0 - rotation[r, 0] * p1
            for r in range(3):
                for s in range(3):
                    ck[r, s] = c[r, 0] * k[0, s] + c[r, 1] * k[1, s] + c[r, 2] * k[2, s]
            for r in range(3):
                for s in range(3):
                    jcj[r, s] += w * c[r, s]
                    jcj[r, 3 + s] += w * ck[r, s]
                    ktck = k[0, r] * ck[0, s] + k[1, r] * ck[1, s] + k[2, r] * ck[2, s]
                    jcj[3 + r, 3 + s] += w * ktck
            # (e_i x b) . (e_j x p) = (b . p) delta_ij - p_i b_j.
            bp = b[0] * p0 + b[1] * p1 + b[2] * p2
            pv = (p0, p1, p2)
            for r in range(3):
                for s in range(3):
                    term = -pv[r] * b[s]
                    if r == s:
                        term += bp
                    second[r, s] -= w * term
            wd = -d2 * w
            for r in range(6):
                for s in range(r, 6):
                    curvature[r, s] += wd * aj[r] * aj[s]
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
