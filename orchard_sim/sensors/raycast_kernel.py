"""The porous canopy's step between two Embree passes, compiled with Numba.

After each pass, every ray that met a leaf cluster's surface decides whether it goes on
(:mod:`orchard_sim.sensors.raycast`): entering a cluster it passes with the canopy's porosity
(a draw, or the coherent hash of the spot it enters at) and restarts where it leaves the
cluster's ellipsoid; leaving one it restarts just beyond. In NumPy that is some twenty array
operations on a few thousand rays per pass, eight passes a scan; here it is one loop.
"""

from __future__ import annotations

import numba
import numpy as np

from orchard_sim.seeding import HASH_MULTIPLIERS

_MULTIPLIERS = np.array(HASH_MULTIPLIERS, dtype=np.uint64)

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
    key *= np.uint64(0xBF58476D1CE4E5B9)
    key ^= key >> np.uint64(27)
    key *= np.uint64(0x94D049BB133111EB)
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
def _exit_distance(
    point: np.ndarray,
    direction: np.ndarray,
    centre: np.ndarray,
    rotation: np.ndarray,
    radii: np.ndarray,
) -> float:
    """Distance from a point on an ellipsoid along ``direction`` to where it leaves it."""
    local_p = np.empty(3)
    local_d = np.empty(3)
    for i in range(3):
        sp = 0.0
        sd = 0.0
        for j in range(3):
            sp += rotation[j, i] * (point[j] - centre[j])
            sd += rotation[j, i] * direction[j]
        local_p[i] = sp / radii[i]
        local_d[i] = sd / radii[i]
    a = local_d[0] * local_d[0] + local_d[1] * local_d[1] + local_d[2] * local_d[2]
    b = 2.0 * (local_p[0] * local_d[0] + local_p[1] * local_d[1] + local_p[2] * local_d[2])
    c = local_p[0] * local_p[0] + local_p[1] * local_p[1] + local_p[2] * local_p[2] - 1.0
    disc = b * b - 4.0 * a * c
    # Grazing hits on the tessellation just outside the true ellipsoid: no skip.
    if disc <= 0.0:
        return 0.0
    return max((-b + np.sqrt(disc)) / (2.0 * a), 0.0)


@numba.njit(cache=True, nogil=True)
def leaf_step(
    active: np.ndarray,
    origins: np.ndarray,
    dirs: np.ndarray,
    distance: np.ndarray,
    face: np.ndarray,
    layers: np.ndarray,
    travelled: np.ndarray,
    face_normal: np.ndarray,
    face_primitive: np.ndarray,
    centre: np.ndarray,
    rotation: np.ndarray,
    radii: np.ndarray,
    mode: int,
    porosity: float,
    draws: np.ndarray,
    cell_m: float,
    shift_m: np.ndarray,
    max_layers: int,
    restart_offset_m: float,
    max_range_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decide which of the ``active`` rays (on a leaf) go on; where they restart.

    Updates ``layers``, ``travelled``, ``distance`` (inf) and ``face`` (-1) of the rays that
    go on, in place. ``draws`` holds one uniform number per active ray (mode
    :data:`PASS_DRAWN`); ``shift_m`` how far each cluster has swayed (K, 3), or (0, 3).

    Returns:
        The rays that go on, their restart points (float32) and remaining ranges (float32).
    """
    n = len(active)
    go_on = np.empty(n, np.int64)
    point = np.empty(3)
    direction = np.empty(3)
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
        skip = 0.0
        if entering:
            cluster = face_primitive[prim]
            for i in range(3):
                direction[i] = dirs[ray, i]
                point[i] = np.float64(origins[ray, i]) + direction[i] * distance[ray]
            skip = _exit_distance(
                point, direction, centre[cluster], rotation[cluster], radii[cluster]
            )
        travelled[ray] = distance[ray] + skip + restart_offset_m
        distance[ray] = np.inf
        face[ray] = -1
        go_on[g] = ray
        g += 1
    start = np.empty((g, 3), np.float32)
    remaining = np.empty(g, np.float32)
    for q in range(g):
        ray = go_on[q]
        step = np.float32(travelled[ray])
        for i in range(3):
            start[q, i] = origins[ray, i] + dirs[ray, i] * step
        remaining[q] = np.float32(max_range_m - travelled[ray])
    return go_on[:g], start, remaining
