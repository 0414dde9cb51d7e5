"""NDT registration: analytic derivatives, convergence from a displaced guess, voxel maps."""

from __future__ import annotations

import numpy as np
import pytest

from nav_stack.geometry import quat_from_euler, quat_from_rotvec, quat_to_matrix
from nav_stack.localization.ndt import NdtMap, NdtMatcher, voxel_downsample


def trellis_cloud(rng: np.random.Generator, ground_z: float = 0.0) -> np.ndarray:
    """Three rows of trunks, posts and Y-trellis wires, and the ground."""
    parts = []
    for row in range(3):
        y = 6.0 * row
        for x in np.arange(0.0, 30.0, 3.0):
            h, a = rng.uniform(0.0, 1.0, 300), rng.uniform(0, 2 * np.pi, 300)
            parts.append(np.column_stack([x + 0.07 * np.cos(a), y + 0.07 * np.sin(a), h]))
        for x in np.arange(-1.5, 31.0, 9.0):
            h, a = rng.uniform(0.0, 3.0, 600), rng.uniform(0, 2 * np.pi, 600)
            parts.append(np.column_stack([x + 0.05 * np.cos(a), y + 0.05 * np.sin(a), h]))
        for z in (1.2, 1.8, 2.4):
            for side in (-1.0, 1.0):
                xs = rng.uniform(-1.5, 28.5, 1500)
                offset = side * (z - 0.8) * np.tan(np.radians(30.0))
                parts.append(
                    np.column_stack([xs, np.full_like(xs, y + offset), np.full_like(xs, z)])
                )
    n = 20000
    parts.append(
        np.column_stack(
            [rng.uniform(-5, 35, n), rng.uniform(-3, 15, n), rng.normal(ground_z, 0.01, n)]
        )
    )
    return np.vstack(parts)


def scan_at(cloud, rotation, translation, rng, radius=15.0):
    near = cloud[np.linalg.norm(cloud[:, :2] - translation[:2], axis=1) < radius]
    scan = (near - translation) @ rotation + 0.02 * rng.standard_normal(near.shape)
    return voxel_downsample(scan, 0.5)


def test_voxel_gaussians_are_the_points_mean_and_covariance() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal([0.5, 0.5, 0.5], [0.1, 0.05, 0.02], size=(5000, 3))
    m = NdtMap.from_points(pts, voxel_m=1.0)
    assert len(m) == 1
    np.testing.assert_allclose(m.mean_m[0], pts.mean(axis=0), atol=1e-12)
    cov = np.cov(pts.T)
    np.testing.assert_allclose(np.linalg.inv(m.info[0]), cov, rtol=0.02, atol=1e-7)


def test_gradient_and_hessian_match_finite_differences() -> None:
    # Ground at mid-voxel: no point crosses a voxel face in the finite differences.
    rng = np.random.default_rng(1)
    cloud = trellis_cloud(rng, ground_z=0.5)
    matcher = NdtMatcher(NdtMap.from_points(cloud, 1.0))
    rotation = quat_to_matrix(quat_from_euler(0.0, 0.0, 0.3))
    pts = rng.uniform([5, 2, 0.55], [12, 4, 0.95], size=(300, 3))  # stays inside its voxels
    t = np.array([0.0, 0.0, 0.0])
    _, gradient, hessian, _ = matcher.score_terms(pts, rotation, t, 2)
    eps = 1e-6

    def moved(step):
        r = rotation @ quat_to_matrix(quat_from_rotvec(step[3:]))
        return r, t + step[:3]

    numeric_g = np.zeros(6)
    numeric_h = np.zeros((6, 6))
    for i in range(6):
        step = np.zeros(6)
        step[i] = eps
        plus, minus = (
            matcher.score_terms(pts, *moved(step), 2),
            matcher.score_terms(pts, *moved(-step), 2),
        )
        numeric_g[i] = (plus[0] - minus[0]) / (2 * eps)
        numeric_h[i] = (plus[1] - minus[1]) / (2 * eps)
    np.testing.assert_allclose(gradient, numeric_g, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(hessian, 0.5 * (numeric_h + numeric_h.T), rtol=1e-3, atol=1e-3)


def _skew_rows(v: np.ndarray) -> np.ndarray:
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = -v[:, 2], v[:, 1]
    out[:, 1, 0], out[:, 1, 2] = v[:, 2], -v[:, 0]
    out[:, 2, 0], out[:, 2, 1] = -v[:, 1], v[:, 0]
    return out


def numpy_terms(matcher: NdtMatcher, points_m, rotation, translation_m):
    """The NumPy implementation the compiled kernel replaced (Magnusson's eq. 6.12-6.13)."""
    x = points_m @ rotation.T + translation_m
    pi, vi = matcher.map.neighbours(x)
    d = x[pi] - matcher.map.mean_m[vi]
    info = matcher.map.info[vi]
    a = np.matmul(d[:, None, :], info)[:, 0, :]
    e = np.exp(-0.5 * matcher.d2 * np.einsum("ni,ni->n", a, d))
    value = float(matcher.d1 * e.sum())
    matched = int(np.count_nonzero(np.bincount(pi, minlength=len(points_m))))
    p = points_m[pi]
    w = -matcher.d1 * matcher.d2 * e
    b = a @ rotation
    aj = np.concatenate([a, np.cross(p, b)], axis=1)
    gradient = w @ aj
    k = -np.matmul(rotation, _skew_rows(p))
    ck = np.matmul(info, k)
    jcj = np.zeros((6, 6))
    jcj[:3, :3] = np.tensordot(w, info, axes=1)
    jcj[:3, 3:] = np.tensordot(w, ck, axes=1)
    jcj[3:, :3] = jcj[:3, 3:].T
    jcj[3:, 3:] = np.tensordot(w[:, None, None] * k, ck, axes=([0, 1], [0, 1]))
    second = -np.tensordot(w[:, None, None] * _skew_rows(b), _skew_rows(p), axes=([0, 2], [0, 2]))
    curvature = -matcher.d2 * (aj * w[:, None]).T @ aj
    curvature[3:, 3:] += 0.5 * (second + second.T)
    return value, gradient, jcj + curvature, matched


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_score_is_the_numpy_one(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cloud = trellis_cloud(rng)
    matcher = NdtMatcher(NdtMap.from_points(cloud, 1.0))
    rotation = quat_to_matrix(quat_from_euler(0.02, -0.01, rng.uniform(-np.pi, np.pi)))
    translation = np.array([rng.uniform(8, 20), rng.uniform(2, 10), 0.3])
    scan = scan_at(cloud, rotation, translation, rng)
    guess_t = translation + np.array([0.2, -0.1, 0.05])
    value, gradient, hessian, matched = matcher.score_terms(scan, rotation, guess_t, 2)
    ref_value, ref_gradient, ref_hessian, ref_matched = numpy_terms(
        matcher, scan, rotation, guess_t
    )
    assert matched == ref_matched > 0.9 * len(scan)
    assert value == pytest.approx(ref_value, rel=1e-9)
    np.testing.assert_allclose(gradient, ref_gradient, rtol=1e-9, atol=1e-9 * abs(ref_value))
    np.testing.assert_allclose(hessian, ref_hessian, rtol=1e-9, atol=1e-9 * abs(ref_value))
    # Order 0: the objective and the matched count alone.
    assert matcher.score_terms(scan, rotation, guess_t, 0)[0] == pytest.approx(value, rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_the_pose_from_a_40_cm_5_degree_error(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cloud = trellis_cloud(rng)
    matcher = NdtMatcher(NdtMap.from_points(cloud, 1.0))
    yaw = rng.uniform(-np.pi, np.pi)
    rotation = quat_to_matrix(quat_from_euler(0.0, 0.0, yaw))
    translation = np.array([rng.uniform(8, 20), rng.uniform(2, 10), 0.25])
    scan = scan_at(cloud, rotation, translation, rng)
    start_r = quat_to_matrix(quat_from_euler(0.01, -0.01, yaw + np.radians(5.0)))
    start_t = translation + np.array([0.3, -0.3, 0.05])
    result = matcher.align(scan, start_r, start_t)
    assert result.converged
    assert np.linalg.norm(result.translation_m[:2] - translation[:2]) < 0.02
    assert abs(result.translation_m[2] - translation[2]) < 0.02
    heading = np.arctan2(result.rotation[1, 0], result.rotation[0, 0])
    assert abs(np.degrees(np.angle(np.exp(1j * (heading - yaw))))) < 0.1
    assert result.score > 0.5 and result.matched_fraction > 0.95


def test_a_scan_far_from_the_map_scores_low() -> None:
    rng = np.random.default_rng(3)
    cloud = trellis_cloud(rng)
    matcher = NdtMatcher(NdtMap.from_points(cloud, 1.0))
    rotation = np.eye(3)
    scan = scan_at(cloud, rotation, np.array([10.0, 3.0, 0.25]), rng)
    good = matcher.align(scan, rotation, np.array([10.0, 3.0, 0.25]))
    lost = matcher.align(scan, rotation, np.array([10.0, 3.0, 6.0]), prior_weight=np.zeros(6))
    assert good.score > 0.5
    assert lost.score < 0.5 * good.score


def test_a_map_too_large_for_the_dense_index_scores_the_same(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import nav_stack.localization.ndt as ndt

    rng = np.random.default_rng(4)
    cloud = trellis_cloud(rng)
    rotation = quat_to_matrix(quat_from_euler(0.0, 0.0, 0.4))
    translation = np.array([12.0, 6.0, 0.3])
    scan = scan_at(cloud, rotation, translation, rng)
    dense = NdtMatcher(NdtMap.from_points(cloud, 1.0))
    assert dense.map.lookup[0].size > 0  # built now, before the limit is lowered
    monkeypatch.setattr(ndt, "MAX_LOOKUP_CELLS", 1)
    searched = NdtMatcher(NdtMap.from_points(cloud, 1.0))
    assert searched.map.lookup[0].size == 0
    a = dense.score_terms(scan, rotation, translation + 0.1, 2)
    b = searched.score_terms(scan, rotation, translation + 0.1, 2)
    assert a[0] == b[0] and a[3] == b[3] > 0
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[2], b[2])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_voxel_grouping_is_the_np_unique_it_replaced(seed: int) -> None:
    """Centroids and first points of each voxel, the same to the bit as np.unique's; the
    compiled voxel keys, those NumPy packs (float64 points; float32 ones divide in float32)."""
    from nav_stack.localization.ndt import _keys, voxel_first_indices, voxel_keys

    rng = np.random.default_rng(seed)
    for trial in range(20):
        n = int(rng.integers(1, 30_000))
        points = rng.normal(0.0, rng.uniform(0.5, 40.0), (n, 3)) + rng.uniform(-100, 100, 3)
        if trial % 3 == 0:
            points = np.round(points, 1)  # many points on one spot, and on voxel faces
        voxel_m = float(rng.choice([0.1, 0.2, 0.5, 1.0]))
        keys = _keys(np.floor(points / voxel_m).astype(np.int64))
        np.testing.assert_array_equal(voxel_keys(points, voxel_m), keys)
        single = points.astype(np.float32)
        np.testing.assert_array_equal(
            voxel_keys(single, voxel_m), _keys(np.floor(single / voxel_m).astype(np.int64))
        )
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        centroids = np.column_stack(
            [np.bincount(inverse, weights=points[:, k]) / counts for k in range(3)]
        )
        _, first = np.unique(keys, return_index=True)
        assert 0 < len(counts) <= n
        np.testing.assert_array_equal(voxel_downsample(points, voxel_m), centroids)
        np.testing.assert_array_equal(voxel_first_indices(points, voxel_m), np.sort(first))
    assert voxel_downsample(np.zeros((0, 3)), 0.5).shape == (0, 3)
    assert len(voxel_first_indices(np.zeros((0, 3)), 0.5)) == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_voxel_moments_are_the_bincounts_they_replaced(seed: int) -> None:
    """A map's per-voxel counts, sums and sums of products, the same to the bit as the
    ``np.bincount`` passes NdtMap.from_points made (so are the maps built from them)."""
    from nav_stack.localization.ndt import voxel_inverse
    from nav_stack.localization.ndt_kernel import group_moments

    rng = np.random.default_rng(seed)
    for trial in range(10):
        n = int(rng.integers(1, 50_000))
        points = rng.normal(0.0, rng.uniform(0.5, 40.0), (n, 3)) + rng.uniform(-100, 100, 3)
        if trial % 3 == 0:
            points = np.round(points, 1)
        unique, inverse = voxel_inverse(points, 1.0)
        g = len(unique)
        outer = np.einsum("ni,nj->nij", points, points).reshape(-1, 9)
        counts, sums, second = group_moments(points, inverse, g)
        np.testing.assert_array_equal(counts, np.bincount(inverse, minlength=g))
        for k in range(3):
            np.testing.assert_array_equal(sums[:, k], np.bincount(inverse, points[:, k], g))
        for k in range(9):
            np.testing.assert_array_equal(second[:, k], np.bincount(inverse, outer[:, k], g))
