"""The compiled field-realism kernels give, to the bit, what the NumPy they replaced gave.

The closed loop downstream (KISS-ICP in a factor graph) turns a 1e-13 m change in a range
into a different run, so each kernel is held here to the NumPy expressions it replaced
(copied below as they were), on seeded random inputs that reach every branch.
"""

from __future__ import annotations

import math

import numpy as np

from nav_stack.geometry import quat_to_matrix
from orchard_sim.sensors.imu import ADC_COUNTS, _readout
from orchard_sim.sensors.lidar_kernel import (
    footprint_edges_block,
    footprint_mix,
    grass_ranges,
    kept_returns,
    rays_on,
)
from orchard_sim.sensors.raycast import RayHits
from orchard_sim.sensors.raycast_kernel import restart_rays, take_hits
from orchard_sim.sensors.wire_kernel import wire_band, wire_coverage
from orchard_sim.world.magnetics import _poles_field


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1)[:, None]


def _wire_coverage_numpy(ray, wire, origins_m, directions, start, axis, length_m, r, beam, limit):
    o = origins_m[ray].astype(float)
    d = directions[ray].astype(float)
    a, u = start[wire], axis[wire]
    w0 = o - a
    b = np.einsum("ij,ij->i", d, u)
    dw, uw = np.einsum("ij,ij->i", d, w0), np.einsum("ij,ij->i", u, w0)
    denom = np.maximum(1.0 - b * b, 1e-12)
    s = np.clip((uw - b * dw) / denom, 0.0, length_m[wire])
    q = a + s[:, None] * u
    t = np.einsum("ij,ij->i", q - o, d)
    gap = o + t[:, None] * d - q
    delta = np.linalg.norm(gap, axis=1)
    across = gap / np.maximum(delta, 1e-12)[:, None]
    level = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    c_h = (across[:, 0] * d[:, 1] - across[:, 1] * d[:, 0]) / level
    c_d = np.einsum("ij,ij->i", across, d)
    c_v = np.sqrt(np.maximum(1.0 - c_h * c_h - c_d * c_d, 0.0))
    width_h = beam[0] + beam[2] * t
    width_v = beam[1] + beam[3] * t
    width = np.hypot(width_h * c_h, width_v * c_v)
    lo = np.maximum(delta - r, -0.5 * width)
    hi = np.minimum(delta + r, 0.5 * width)
    share = np.clip((hi - lo) / np.maximum(width, 1e-12), 0.0, 1.0)
    keep = (share > 0.0) & (t > 0.0) & (t < np.minimum(limit[ray], 30.0))
    aim = q[keep] - o[keep]
    aim /= np.linalg.norm(aim, axis=1)[:, None]
    return keep, t[keep], share[keep], aim


def test_the_wire_footprint_kernels_are_the_numpy_they_replaced() -> None:
    rng = np.random.default_rng(11)
    n, n_wires = 20_000, 40
    origins = (rng.uniform(-5.0, 5.0, (n, 3)) + np.array([0.0, 0.0, 1.5])).astype(np.float32)
    directions = _unit(rng, n)
    limit = np.where(rng.random(n) < 0.2, np.inf, rng.uniform(0.5, 60.0, n))
    start = rng.uniform(-8.0, 8.0, (n_wires, 3))
    span = rng.uniform(-8.0, 8.0, (n_wires, 3))
    length = np.linalg.norm(span, axis=1)
    axis = span / length[:, None]
    # The band: the same rays and float32 arrays as the NumPy selection.
    near, o32, d32, reach32 = wire_band(origins, directions, limit, 30.0, 0.8, 2.2)
    reach = np.minimum(limit, 30.0)
    z0 = origins[:, 2]
    z1 = z0 + reach * directions[:, 2]
    want = np.flatnonzero((np.maximum(z0, z1) >= 0.8) & (np.minimum(z0, z1) <= 2.2))
    assert 0 < len(near) < n
    np.testing.assert_array_equal(near, want)
    np.testing.assert_array_equal(o32, origins[want])
    np.testing.assert_array_equal(d32, directions[want].astype(np.float32))
    np.testing.assert_array_equal(reach32, reach[want].astype(np.float32))
    # The geometry: wide beams so that a good share of the pairs is covered.
    ray = near
    wire = rng.integers(0, n_wires, len(ray))
    beam = (0.3, 0.2, 0.05, 0.03)
    keep, t, share, aim = wire_coverage(
        ray, wire, origins, directions, start, axis, length, 0.5, *beam, limit, 30.0
    )
    want_keep, want_t, want_share, want_aim = _wire_coverage_numpy(
        ray, wire, origins, directions, start, axis, length, 0.5, beam, limit
    )
    assert 100 < want_keep.sum() < len(ray)
    np.testing.assert_array_equal(keep, want_keep)
    np.testing.assert_array_equal(t[keep], want_t)
    np.testing.assert_array_equal(share[keep], want_share)
    np.testing.assert_array_equal(aim[keep], want_aim)


def _footprint_numpy(distance_m, face, category, element, n_lasers, edge_at, step, field):
    """Lidar._footprint_returns as it was (NumPy), with the draws given."""
    reflect = np.linspace(0.2, 0.5, category.max() + 1)
    d2 = distance_m.reshape(-1, n_lasers)
    following = np.roll(d2, -1, axis=0)
    both = np.isfinite(d2) & np.isfinite(following)
    edge = both.copy()
    edge[both] = np.abs(d2[both] - following[both]) > 0.1
    cols, lasers = np.nonzero(edge)
    next_cols = (cols + 1) % d2.shape[0]
    a, b = cols * n_lasers + lasers, next_cols * n_lasers + lasers
    apart = (category[face[a]] != category[face[b]]) | (element[face[a]] != element[face[b]])
    cols, lasers, next_cols = cols[apart], lasers[apart], next_cols[apart]
    near = np.minimum(d2[cols, lasers], d2[next_cols, lasers])
    width_rad = field[0] + field[1] / near
    edge_at = edge_at[: len(cols)]
    new_distance, new_face = distance_m.copy(), face.copy()
    for own, other, offset in ((cols, next_cols, edge_at), (next_cols, cols, step - edge_at)):
        share = np.clip((0.5 * width_rad - offset) / width_rad, 0.0, 0.5)
        hit_by = share > 0.0
        ray = own[hit_by] * n_lasers + lasers[hit_by]
        far = other[hit_by] * n_lasers + lasers[hit_by]
        r_own, r_far = distance_m[ray], distance_m[far]
        p_own = (1.0 - share[hit_by]) * reflect[category[face[ray]]] / r_own**2
        p_far = share[hit_by] * reflect[category[face[far]]] / r_far**2
        merged = np.abs(r_own - r_far) < field[2]
        mixed = (p_own * r_own + p_far * r_far) / (p_own + p_far)
        stronger = p_far > p_own
        new_distance[ray] = np.where(merged, mixed, np.where(stronger, r_far, r_own))
        new_face[ray] = np.where(~merged & stronger, face[far], face[ray])
    return (cols, lasers, next_cols), new_distance, new_face, reflect


def test_the_edge_footprint_and_grass_kernels_are_the_numpy_they_replaced() -> None:
    rng = np.random.default_rng(12)
    n_lasers, n_cols = 16, 1800
    n = n_lasers * n_cols
    n_faces = 500
    category = rng.integers(0, 4, n_faces).astype(np.int16)
    element = rng.integers(0, 30, n_faces).astype(np.int32)
    # Runs of rays on one face (no edge), steps between faces, misses.
    face = np.repeat(rng.integers(0, n_faces, n // 8), 8).astype(np.int32)
    face[rng.random(n) < 0.05] = -1
    distance = np.where(face >= 0, rng.uniform(0.5, 40.0, n), np.inf)
    step = 2.0 * np.pi / n_cols
    edge_at = rng.uniform(0.0, step, n)
    field = (3e-3, 0.0127, 0.3)  # divergence (rad), exit width (m), pulse resolution (m)
    (cols, lasers, next_cols), want_d, want_f, reflect = _footprint_numpy(
        distance, face, category, element, n_lasers, edge_at, step, field
    )
    got = footprint_edges_block(
        0, len(distance) // n_lasers, distance, face, category, element, n_lasers, 0.1
    )
    assert len(cols) > 1000
    for g, w in zip(got, (cols, lasers, next_cols), strict=True):
        np.testing.assert_array_equal(g, w)
    new_d, new_f = footprint_mix(
        *got, edge_at[: len(cols)], step, distance, face, category, reflect, n_lasers, *field
    )
    assert (new_d != distance).sum() > 100
    np.testing.assert_array_equal(new_d, want_d)
    np.testing.assert_array_equal(new_f, want_f)
    # The grass: ground rays (category 0) shortened as Lidar._grass_returns did.
    normal = _unit(rng, n_faces).astype(np.float32)
    dirs = _unit(rng, n)
    idx = rays_on(face, category, 0)
    want_idx = np.flatnonzero(face >= 0)
    want_idx = want_idx[category[face[want_idx]] == 0]
    np.testing.assert_array_equal(idx, want_idx)
    depth = rng.exponential(0.05, len(idx))
    sin_grazing = np.abs(np.einsum("ij,ij->i", normal[face[idx]], dirs[idx]))
    shorter = np.maximum(0.1 - depth, 0.0) / np.maximum(sin_grazing, 1e-3)
    want = distance.copy()
    want[idx] = np.maximum(distance[idx] - shorter, 0.5 * distance[idx])
    np.testing.assert_array_equal(grass_ranges(idx, distance, face, normal, dirs, depth, 0.1), want)


def test_the_imu_readout_and_post_field_kernels_are_the_numpy_they_replaced() -> None:
    rng = np.random.default_rng(13)
    for _ in range(2000):
        value = rng.normal(0.0, 30.0, 3)
        offset, tempco = rng.normal(0.0, 0.5, 3), rng.normal(0.0, 0.01, 3)
        warm_k = float(rng.uniform(0.0, 15.0))
        lsb = 2.0 * 39.2 / ADC_COUNTS
        counts = np.round((value + offset + tempco * warm_k) / lsb)
        np.clip(counts, -ADC_COUNTS // 2, ADC_COUNTS // 2 - 1, out=counts)
        np.testing.assert_array_equal(_readout(value, offset, tempco, warm_k, 39.2), counts * lsb)
    # Saturated and half-LSB values round as np.round does (half to even).
    lsb = 2.0 * 1.0 / ADC_COUNTS
    halves = np.array([0.5, 1.5, -2.5]) * lsb
    np.testing.assert_array_equal(
        _readout(halves, np.zeros(3), np.zeros(3), 0.0, 1.0), [0.0, 2 * lsb, -2 * lsb]
    )
    top, bottom = rng.uniform(-15, 15, (60, 3)), rng.uniform(-15, 15, (60, 3))

    def numpy_field(point, near, cube=lambda x: x**3):
        """The pole model as NumPy had it (NumPy's ``** 3``, or ``cube``), and its scale."""
        to_top, to_bottom = point - top[near], point - bottom[near]
        t = to_top / cube(np.linalg.norm(to_top, axis=1, keepdims=True))
        b = to_bottom / cube(np.linalg.norm(to_bottom, axis=1, keepdims=True))
        return 2.5e-7 * (t - b).sum(axis=0), 2.5e-7 * (np.abs(t) + np.abs(b)).sum(axis=0)

    for _ in range(200):
        point = rng.uniform(-15, 15, 3)
        near = rng.choice(60, rng.integers(1, 60), replace=False)
        want, scale = numpy_field(point, near)
        # To the last bits of the terms summed: the kernel cubes with libm's pow, NumPy's
        # ``** 3`` is its SIMD power on an AVX-512 host (1 ulp off libm for 5 % of values).
        got = _poles_field(point, top, bottom, near, 2.5e-7)
        assert np.all(np.abs(got - want) <= 1e-14 * scale)
    # Bit for bit against the same NumPy with libm's pow for the cube, value by value.
    near = np.arange(60)
    libm_cube = np.vectorize(lambda x: math.pow(x, 3.0), otypes=[float])
    want, _ = numpy_field(point, near, libm_cube)
    np.testing.assert_array_equal(_poles_field(point, top, bottom, near, 2.5e-7), want)


def _restart_numpy(go_on, through, origins, dirs, distance, travelled, limit, prim, c, rot, radii):
    """SceneRaycaster.cast's restart as it was (NumPy)."""
    g = go_on[through]
    points = origins[g] + dirs[g] * distance[g, None]
    p = prim[g]
    local_p = np.einsum("nji,nj->ni", rot[p], points - c[p]) / radii[p]
    local_d = np.einsum("nji,nj->ni", rot[p], dirs[g]) / radii[p]
    a = np.einsum("ij,ij->i", local_d, local_d)
    b = 2.0 * np.einsum("ij,ij->i", local_p, local_d)
    cc = np.einsum("ij,ij->i", local_p, local_p) - 1.0
    disc = b * b - 4.0 * a * cc
    t_exit = (-b + np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    skip = np.zeros(len(go_on))
    skip[through] = np.where(disc > 0.0, np.maximum(t_exit, 0.0), 0.0)
    travelled[go_on] = distance[go_on] + skip + 1e-3
    start = origins[go_on] + dirs[go_on] * travelled[go_on, None].astype(np.float32)
    return start, dirs[go_on], (limit[go_on] - travelled[go_on]).astype(np.float32)


def test_the_leaf_restart_kernels_are_the_numpy_they_replaced() -> None:
    rng = np.random.default_rng(14)
    n_prims = 300
    centre = rng.uniform(-10.0, 10.0, (n_prims, 3))
    q = rng.standard_normal((n_prims, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    rotation = quat_to_matrix(q)
    radii = rng.uniform(0.2, 1.0, (n_prims, 3))
    for n in (1, 2, 7, 5000):  # NumPy picks its loops by size: small batches too
        origins = rng.uniform(-10.0, 10.0, (n, 3)).astype(np.float32)
        dirs = _unit(rng, n).astype(np.float32)
        # Rays that hit the surface of their cluster: from its centre outwards, or inwards.
        face = rng.integers(0, n_prims, n).astype(np.int32)
        distance = rng.uniform(0.1, 30.0, n)
        limit = np.full(n, 100.0) if n % 2 else rng.uniform(30.0, 100.0, n)
        go_on = np.sort(rng.choice(n, max(1, n // 2), replace=False))
        through = rng.random(len(go_on)) < 0.7
        # Half the entering rays start inside their ellipsoid (a real exit), half anywhere.
        inside = go_on[through][::2]
        offset = radii[face[inside]] * 0.5 * _unit(rng, len(inside))
        at = centre[face[inside]] + np.einsum("nij,nj->ni", rotation[face[inside]], offset)
        origins[inside] = (at - dirs[inside] * distance[inside, None]).astype(np.float32)
        travelled = np.zeros(n)
        want = _restart_numpy(
            go_on, through, origins, dirs, distance, travelled, limit, face, centre, rotation, radii
        )
        got_travelled, got_distance, got_face = np.zeros(n), distance.copy(), face.copy()
        got = restart_rays(
            go_on,
            through,
            origins,
            dirs,
            got_distance,
            got_face,
            got_travelled,
            limit,
            np.arange(n_prims, dtype=np.int32),
            centre,
            rotation,
            radii,
            1e-3,
        )
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        np.testing.assert_array_equal(got_travelled, travelled)
        assert np.all(np.isinf(got_distance[go_on])) and np.all(got_face[go_on] == -1)
        # The hits of the restarted rays: recorded, and the leaves among them go on.
        t_next = rng.uniform(0.0, 5.0, len(go_on)).astype(np.float32)
        face_next = np.where(rng.random(len(go_on)) < 0.3, -1, rng.integers(0, n_prims, len(go_on)))
        is_leaf = rng.random(n_prims) < 0.5
        active = take_hits(go_on, t_next, face_next, got_travelled, got_distance, got_face, is_leaf)
        hit = face_next >= 0
        np.testing.assert_array_equal(got_distance[go_on[hit]], travelled[go_on[hit]] + t_next[hit])
        np.testing.assert_array_equal(got_face[go_on[hit]], face_next[hit])
        np.testing.assert_array_equal(active, go_on[hit][is_leaf[face_next[hit]]])
    assert through.sum() > 1000


def test_the_kept_returns_kernel_is_the_numpy_it_replaced() -> None:
    rng = np.random.default_rng(15)
    n, n_faces = 28_800, 1000
    measured = np.where(rng.random(n) < 0.1, np.inf, rng.uniform(0.0, 120.0, n))
    returned = rng.random(n) < 0.8
    draws = rng.random(n)
    directions = _unit(rng, n)
    ring, azimuth, offset = rng.integers(0, 16, n), rng.random(n), rng.random(n)
    intensity = rng.integers(0, 256, n).astype(np.uint8)
    face = np.where(rng.random(n) < 0.1, -1, rng.integers(0, n_faces, n)).astype(np.int32)
    category = rng.integers(0, 7, n_faces).astype(np.int16)
    element = rng.integers(0, 50, n_faces).astype(np.int32)
    keep = returned & (measured >= 0.3) & (measured <= 100.0) & (draws >= 0.05)
    r = measured[keep]
    hits = RayHits(measured, face, np.zeros(n, np.int8), category, element)
    want_category, want_element = hits.labels(keep)  # what the scan's labels were made by
    for kept_intensity in (intensity, np.zeros(0, np.uint8)):
        got = kept_returns(
            returned,
            measured,
            0.3,
            100.0,
            draws,
            0.05,
            directions,
            ring,
            azimuth,
            offset,
            kept_intensity,
            face,
            category,
            element,
        )
        want = (
            directions[keep] * r[:, None],
            r,
            ring[keep],
            azimuth[keep],
            offset[keep],
            kept_intensity[keep] if len(kept_intensity) else kept_intensity,
            want_category,
            want_element,
        )
        assert 10_000 < len(r) < n
        for g, w in zip(got, want, strict=True):
            assert g.dtype == w.dtype
            np.testing.assert_array_equal(g, w)
