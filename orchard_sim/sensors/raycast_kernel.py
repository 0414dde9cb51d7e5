"""The porous canopy's decision between two Embree passes, compiled with Numba.

After each pass, every ray that met a leaf cluster's surface decides whether it goes on
(:mod:`orchard_sim.sensors.raycast`): entering a cluster it passes with the canopy's porosity
(a draw, or the coherent hash of the spot it enters at); leaving one it always goes on. In
NumPy the decision is a dozen array operations on a few thousand rays per pass, eight passes a
scan; here it is one loop. Where a ray restarts stays in NumPy: the closed loop downstream
(KISS-ICP in a factor graph) turned a 1e-13 m change in the ranges into a different run.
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
                at = np.empty(3)
                for i in range(3):
                    at[i] = np.float64(origins[ray, i]) + np.float64(dirs[ray, i]) * distance[ray]
                    if shift_m.shape[0] > 0:
                        at[i] -= shift_m[cluster, i]
                passes = _passes_at(at[0], at[1], at[2], cluster, cell_m, porosity)
            elif mode == PASS_DRAWN:
                passes = draws[q] < porosity
        if not passes or layers[ray] >= max_layers:
            continue
        go_on[g] = ray
        through[g] = entering
        g += 1
    return go_on[:g], through[:g]
