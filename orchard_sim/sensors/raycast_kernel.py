"""The porous canopy's decision between two Embree passes, compiled with Numba.

After each pass, every ray that met a leaf cluster's surface decides whether it goes on
(:mod:`orchard_sim.sensors.raycast`): entering a cluster it passes with the canopy's porosity
(a draw, or the coherent hash of the spot it enters at); leaving one it always goes on. In
NumPy the decision is a dozen array operations on a few thousand rays per pass, eight passes a
scan; here it is one loop. Where a ray restarts (:func:`restart_rays`) and what it meets next
(:func:`take_hits`) are compiled too, to the bit what NumPy made of them: the closed loop
downstream (KISS-ICP in a factor graph) turned a 1e-13 m change in the ranges into a
different run (``tests/sensors/test_kernels.py`` holds them to the NumPy).
"""

from __future__ import annotations

import numba
import numpy as np

from orchard_sim.seeding import HASH_MULTIPLIERS, SPLITMIX_MULTIPLIERS

_MULTIPLIERS = np.array(HASH_MULTIPLIERS, dtype=np.uint64)
_SPLITMIX = np.array(SPLITMIX_MULTIPLIERS, dtype=np.uint64)

PASS_NONE = 0
"""Leaves stop every ray that enters them."""
PASS_DRAWN = 1
"""Whether a ray passes is a draw per ray and pass (``draws``)."""
PASS_COHERENT = 2
"""Whether a ray passes is fixed by the spot it enters at (:func:`coherent_pass`)."""


@numba.njit(cache=True, nogil=True)
def place_uniform4(a: np.int64, b: np.int64, c: np.int64, d: np.uint64) -> float:
    """:func:`orchard_sim.seeding.place_uniform` of one row of four columns."""
    key = np.uint64(0)
    key ^= np.uint64(a) * _MULTIPLIERS[0]
    key ^= np.uint64(b) * _MULTIPLIERS[1]
    key ^= np.uint64(c) * _MULTIPLIERS[2]
    key ^= np.uint64(d) * _MULTIPLIERS[3]
    key ^= key >> np.uint64(30)
    key *= _SPLITMIX[0]
    key ^= key >> np.uint64(27)
    key *= _SPLITMIX[1]
    key ^= key >> np.uint64(31)
    return float(key >> np.uint64(11)) / float(1 << 53)


@numba.njit(cache=True, nogil=True)
def _passes_at(
    x: float, y: float, z: float, cluster: np.int64, cell_m: float, porosity: float
) -> bool:
    cells_x = np.int64(np.floor(x / cell_m))
    cells_y = np.int64(np.floor(y / cell_m))
    cells_z = np.int64(np.floor(z / cell_m))
    return place_uniform4(cells_x, cells_y, cells_z, np.uint64(cluster)) < porosity


@numba.njit(cache=True, nogil=True)
def coherent_pass(
    points_m: np.ndarray, cluster: np.ndarray, cell_m: float, porosity: float
) -> np.ndarray:
    """Whether a ray entering leaf ``cluster`` at ``points_m`` passes, fixed per cell of space.

    Cells are ``cell_m`` wide within each cluster; a share ``porosity`` of them pass. The cell
    and the cluster are hashed to a uniform number in [0, 1) (:func:`place_uniform4`): no
    state, so the same spot answers the same in every sweep and every process.
    """
    out = np.empty(len(points_m), np.bool_)
    for i in range(len(points_m)):
        out[i] = _passes_at(
            points_m[i, 0], points_m[i, 1], points_m[i, 2], cluster[i], cell_m, porosity
        )
    return out


@numba.njit(cache=True, nogil=True)
def leaf_step(
    active: np.ndarray,
    origins: np.ndarray,
    dirs: np.ndarray,
    distance: np.ndarray,
    face: np.ndarray,
    layers: np.ndarray,
    face_normal: np.ndarray,
    face_primitive: np.ndarray,
    mode: int,
    porosity: float,
    draws: np.ndarray,
    cell_m: float,
    shift_m: np.ndarray,
    max_layers: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Decide which of the ``active`` rays (on a leaf) go on.

    Counts the clusters entered in ``layers`` (in place). ``draws`` holds one uniform number
    per active ray (mode :data:`PASS_DRAWN`); ``shift_m`` how far each cluster has swayed
    (K, 3), or (0, 3). Where the rays restart is the caller's (in NumPy, so the ranges are
    the same to the bit as they always were).

    Returns:
        The rays that go on, and whether each entered its cluster (it restarts beyond it)
        rather than left it (it restarts just beyond the leaf).
    """
    n = len(active)
    go_on = np.empty(n, np.int64)
    through = np.empty(n, np.bool_)
    g = 0
    for q in range(n):
        ray = active[q]
        prim = face[ray]
        dot = (
            face_normal[prim, 0] * dirs[ray, 0]
            + face_normal[prim, 1] * dirs[ray, 1]
            + face_normal[prim, 2] * dirs[ray, 2]
        )
        entering = dot < 0.0
        passes = not entering
        if entering:
            layers[ray] += 1
            if mode == PASS_COHERENT:
                cluster = face_primitive[prim]
                d = distance[ray]
                x = np.float64(origins[ray, 0]) + np.float64(dirs[ray, 0]) * d
                y = np.float64(origins[ray, 1]) + np.float64(dirs[ray, 1]) * d
                z = np.float64(origins[ray, 2]) + np.float64(dirs[ray, 2]) * d
                if shift_m.shape[0] > 0:
                    x -= shift_m[cluster, 0]
                    y -= shift_m[cluster, 1]
                    z -= shift_m[cluster, 2]
                passes = _passes_at(x, y, z, cluster, cell_m, porosity)
            elif mode == PASS_DRAWN:
                passes = draws[q] < porosity
        if not passes or layers[ray] >= max_layers:
            continue
        go_on[g] = ray
        through[g] = entering
        g += 1
    return go_on[:g], through[:g]


@numba.njit(cache=True, nogil=True)
def restart_rays(
    go_on: np.ndarray,
    through: np.ndarray,
    origins: np.ndarray,
    dirs: np.ndarray,
    distance: np.ndarray,
    face: np.ndarray,
    travelled: np.ndarray,
    limit_m: np.ndarray,
    face_primitive: np.ndarray,
    centre_m: np.ndarray,
    rotation: np.ndarray,
    radii_m: np.ndarray,
    restart_offset_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the rays ``go_on`` restart, and the float32 rays Embree casts from there.

    A ray that entered its cluster (``through``) skips to where it leaves the analytic
    ellipsoid; every one restarts ``restart_offset_m`` beyond. Sets ``travelled`` and undoes
    the hit (``distance`` inf, ``face`` -1) in place. Returns the restart points, the
    directions and the ranges left, as float32.

    The numbers are NumPy's to the bit (:meth:`SceneRaycaster.cast` made them so before):
    ``einsum("nji,nj->ni")`` sums ``(r0 p0 + r1 p1) + r2 p2``, a three-term
    ``einsum("ij,ij->i")`` ``(x0 y0 + x2 y2) + x1 y1``; the restart point is float32
    arithmetic, as NumPy's on float32 arrays.
    """
    n = len(go_on)
    start = np.empty((n, 3), np.float32)
    towards = np.empty((n, 3), np.float32)
    remaining = np.empty(n, np.float32)
    lp = np.empty(3)
    ld = np.empty(3)
    for k in range(n):
        ray = go_on[k]
        skip = 0.0
        if through[k]:
            prim = face_primitive[face[ray]]
            d = distance[ray]
            p0 = np.float64(origins[ray, 0]) + np.float64(dirs[ray, 0]) * d - centre_m[prim, 0]
            p1 = np.float64(origins[ray, 1]) + np.float64(dirs[ray, 1]) * d - centre_m[prim, 1]
            p2 = np.float64(origins[ray, 2]) + np.float64(dirs[ray, 2]) * d - centre_m[prim, 2]
            r = rotation[prim]
            for i in range(3):
                lp[i] = ((r[0, i] * p0 + r[1, i] * p1) + r[2, i] * p2) / radii_m[prim, i]
                ld[i] = (
                    (r[0, i] * np.float64(dirs[ray, 0]) + r[1, i] * np.float64(dirs[ray, 1]))
                    + r[2, i] * np.float64(dirs[ray, 2])
                ) / radii_m[prim, i]
            a = (ld[0] * ld[0] + ld[2] * ld[2]) + ld[1] * ld[1]
            b = 2.0 * ((lp[0] * ld[0] + lp[2] * ld[2]) + lp[1] * ld[1])
            c = ((lp[0] * lp[0] + lp[2] * lp[2]) + lp[1] * lp[1]) - 1.0
            disc = b * b - 4.0 * a * c
            # Grazing hits on the tessellation just outside the true ellipsoid: no skip.
            if disc > 0.0:
                skip = max((-b + np.sqrt(max(disc, 0.0))) / (2.0 * a), 0.0)
        travelled[ray] = distance[ray] + skip + restart_offset_m
        distance[ray] = np.inf
        face[ray] = -1
        t32 = np.float32(travelled[ray])
        for i in range(3):
            start[k, i] = origins[ray, i] + dirs[ray, i] * t32
            towards[k, i] = dirs[ray, i]
        remaining[k] = np.float32(limit_m[ray] - travelled[ray])
    return start, towards, remaining


@numba.njit(cache=True, nogil=True)
def take_hits(
    go_on: np.ndarray,
    t_next: np.ndarray,
    face_next: np.ndarray,
    travelled: np.ndarray,
    distance: np.ndarray,
    face: np.ndarray,
    is_leaf: np.ndarray,
) -> np.ndarray:
    """Record the restarted rays' hits (in place); returns those that met a leaf again."""
    active = np.empty(len(go_on), np.int64)
    g = 0
    for k in range(len(go_on)):
        if face_next[k] < 0:
            continue
        ray = go_on[k]
        distance[ray] = travelled[ray] + np.float64(t_next[k])
        face[ray] = face_next[k]
        if is_leaf[face_next[k]]:
            active[g] = ray
            g += 1
    return active[:g]
