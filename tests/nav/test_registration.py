"""Registration of simulated orchard scans: ICP from a close guess, SIFT-ICP from poor ones."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

from nav_stack.geometry import quat_from_euler, quat_to_matrix
from nav_stack.localization.lidar_ins import KissIcpIns, KissOdometry
from nav_stack.localization.ndt import voxel_downsample, voxel_first_points
from nav_stack.messages import Extrinsics
from nav_stack.registration.features import fpfh, normals
from nav_stack.registration.icp import Registration, icp, rigid_fit
from nav_stack.registration.sift_icp import sift_icp
from orchard_sim.config import CanopyConfig, LidarConfig
from orchard_sim.sensors.lidar import Lidar
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.world.mesh import static_mesh
from tests.sensors.stubs import PoseTrack

VOXEL_M = 0.1
IDENTITY = Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))


@pytest.fixture(scope="module")
def orchard_lidar(small_layout) -> Lidar:
    caster = SceneRaycaster(static_mesh(small_layout))
    return Lidar(LidarConfig(), CanopyConfig(porosity=0.0), caster, IDENTITY)


def yaw_rotation(yaw_rad: float) -> np.ndarray:
    return quat_to_matrix(quat_from_euler(0.0, 0.0, yaw_rad))


def scan_from(lidar: Lidar, position: np.ndarray, yaw_rad: float, seed: int) -> np.ndarray:
    """The sensor-frame points of a sweep from a standing, level sensor, without the ground
    (its rings move with the sensor and would pull ICP towards no motion), thinned to 0.1 m.
    """
    track = PoseTrack(lambda t: (position, yaw_rotation(yaw_rad)))
    track.stamp_s = 0.1
    points = lidar.measure(track, np.random.default_rng(seed)).points_m
    return voxel_downsample(points[points[:, 2] > 0.3 - position[2]], VOXEL_M)


def test_rigid_fit_recovers_a_motion_exactly_from_pairs() -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(100, 3))
    rotation = quat_to_matrix(quat_from_euler(0.3, -0.2, 1.1))
    moved = points @ rotation.T + [1.0, -2.0, 0.5]
    fit_r, fit_t = rigid_fit(points, moved)
    np.testing.assert_allclose(fit_r, rotation, atol=1e-12)
    np.testing.assert_allclose(fit_t, [1.0, -2.0, 0.5], atol=1e-12)
    assert np.linalg.det(rigid_fit(points, -points)[0]) == pytest.approx(1.0)  # no reflection


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_icp_recovers_the_motion_between_two_orchard_scans(orchard_lidar, seed: int) -> None:
    rng = np.random.default_rng(seed)
    start = np.array([4.0, 3.0, 0.7])
    step = np.array([rng.uniform(0.3, 0.6), rng.uniform(-0.05, 0.05), 0.0])
    turn = np.radians(rng.uniform(-3.0, 3.0))
    yaw0 = np.radians(rng.uniform(-5, 5))
    first = scan_from(orchard_lidar, start, yaw0, seed)
    second = scan_from(orchard_lidar, start + yaw_rotation(yaw0) @ step, yaw0 + turn, seed + 10)
    # The second sensor frame in the first: what ICP must find from an identity guess.
    true_r, true_t = yaw_rotation(turn), step
    found = icp(second, first, max_correspondence_m=1.0, levelled=True)
    assert found.converged and found.iterations < 50
    angle = np.arccos(np.clip(0.5 * (np.trace(found.rotation.T @ true_r) - 1.0), -1.0, 1.0))
    # Measured on seeds 0-2: 0.4-1.4 cm and 0.19-0.22 deg. Point-to-point pairs points,
    # not surfaces: two viewpoints sample each trunk at different spots, which biases the
    # fit by a fraction of a degree (point-to-plane or a coarse-to-fine pipeline do better).
    assert np.linalg.norm(found.translation_m - true_t) < 0.03
    assert np.degrees(angle) < 0.4
    assert found.residual_m < 0.2  # leaves and trunks sampled apart, 2 cm range noise


def test_icp_recovers_a_motion_of_the_same_cloud_exactly(orchard_lidar) -> None:
    cloud = scan_from(orchard_lidar, np.array([4.0, 3.0, 0.7]), 0.0, 0)
    rotation, translation = yaw_rotation(np.radians(2.0)), np.array([0.3, -0.1, 0.0])
    found = icp(cloud, cloud @ rotation.T + translation, max_correspondence_m=1.0)
    assert found.converged
    np.testing.assert_allclose(found.rotation, rotation, atol=1e-9)
    np.testing.assert_allclose(found.translation_m, translation, atol=1e-9)
    assert found.residual_m < 1e-9 and found.inlier_fraction == 1.0


def test_the_fitness_rule_stops_icp_sooner_near_the_same_answer(orchard_lidar) -> None:
    start = np.array([4.0, 3.0, 0.7])
    first = scan_from(orchard_lidar, start, 0.0, 3)
    second = scan_from(orchard_lidar, start + np.array([0.4, 0.02, 0.0]), np.radians(1.5), 13)
    strict = icp(second, first, max_correspondence_m=1.0, levelled=True)
    quick = icp(second, first, max_correspondence_m=1.0, levelled=True, relative_mse_tolerance=1e-3)
    assert quick.converged and quick.iterations < strict.iterations
    # Measured: 10 iterations against 17, 3 mm short of the strict answer (0.4 m step).
    assert np.linalg.norm(quick.translation_m - strict.translation_m) < 0.01
    assert quick.residual_m >= strict.residual_m - 1e-6


def _yaw_and_offset_errors(found: Registration, true_yaw_rad: float, true_t: np.ndarray):
    yaw = np.arctan2(found.rotation[1, 0], found.rotation[0, 0])
    yaw_error = abs((yaw - true_yaw_rad + np.pi) % (2.0 * np.pi) - np.pi)
    return float(np.linalg.norm(found.translation_m[:2] - true_t[:2])), np.degrees(yaw_error)


def test_fpfh_does_not_change_when_the_sensor_turns(orchard_lidar) -> None:
    cloud = scan_from(orchard_lidar, np.array([4.0, 3.0, 0.7]), 0.0, 0)
    turned = cloud @ yaw_rotation(np.radians(40.0)).T
    # The Darboux angles depend only on the points' relative positions and normals (which
    # face the sensor at the origin, turned with the cloud): the same histograms, but for
    # angles that fall within rounding of a bin edge.
    here = fpfh(cloud, normals(cloud, 0.4), 1.5)
    there = fpfh(turned, normals(turned, 0.4), 1.5)
    same = np.all(np.abs(here - there) < 1e-6, axis=1)
    assert same.mean() > 0.99  # measured: every one of them


def test_sift_icp_succeeds_from_poor_guesses_where_icp_fails(orchard_lidar) -> None:
    """The study's comparison: a second scan 0.5-2 m on and turned 25-45 degrees, both
    registered from the identity. Point-to-point ICP pairs each point with the nearest one
    of the wrong tree and stalls; SIFT-ICP's coarse alignment does not need the guess.
    """
    icp_ok = sift_ok = 0
    iterations: dict[str, list[int]] = {"icp": [], "sift": []}
    cases = 12
    for seed in range(cases):
        rng = np.random.default_rng(100 + seed)
        start = np.array([rng.uniform(6.0, 12.0), 3.0 + rng.normal(0.0, 0.2), 0.7])
        step = np.array([rng.uniform(0.5, 2.0), rng.normal(0.0, 0.2), 0.0])
        turn = rng.choice([-1.0, 1.0]) * np.radians(rng.uniform(25.0, 45.0))
        first = scan_from(orchard_lidar, start, 0.0, seed)
        second = scan_from(orchard_lidar, start + step, turn, seed + 50)
        plain = icp(second, first, max_correspondence_m=1.0, levelled=True)
        fine, coarse = sift_icp(second, first, np.random.default_rng(seed), levelled=True)
        assert coarse is not None
        for found, name in ((plain, "icp"), (fine, "sift")):
            offset, yaw = _yaw_and_offset_errors(found, turn, step)
            ok = offset < 0.1 and yaw < 1.0
            icp_ok += ok and name == "icp"
            sift_ok += ok and name == "sift"
            iterations[name].append(found.iterations)
    # Measured over these 12 cases: SIFT-ICP 10/12 (the two misses one tree off along the
    # row), ICP 4/12 (stuck up to 40 degrees off); ICP's iterations after the coarse
    # alignment 9-21 (median 13) against plain ICP's 36-50 (median 50).
    assert sift_ok >= 9
    assert icp_ok <= 5
    assert np.median(iterations["sift"]) < 0.5 * np.median(iterations["icp"])


def test_thinning_keeps_one_measured_point_per_voxel() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-3.0, 3.0, size=(5000, 3))
    thinned = voxel_first_points(points, 0.5)
    keys = np.floor(points / 0.5).astype(int)
    assert len(thinned) == len(np.unique(keys, axis=0))  # every occupied voxel, once
    # Each kept point is the first of its voxel's points, in the cloud's order.
    first_of: dict[tuple[int, ...], int] = {}
    for k, key in enumerate(map(tuple, keys)):
        first_of.setdefault(key, k)
    np.testing.assert_array_equal(thinned, points[sorted(first_of.values())])
    assert voxel_first_points(np.zeros((0, 3)), 0.5).shape == (0, 3)


def _raw_scan(lidar: Lidar, position: np.ndarray, seed: int) -> np.ndarray:
    track = PoseTrack(lambda t: (position, np.eye(3)))
    track.stamp_s = 0.1
    points = lidar.measure(track, np.random.default_rng(seed)).points_m
    return points[points[:, 2] > 0.3 - position[2]]


def test_measured_points_register_a_sweep_step_closer_than_voxel_centroids(
    orchard_lidar,
) -> None:
    # sift_icp_ins's case: sweeps 4-10 cm apart (0.4-1 m/s at 10 Hz) thinned to 0.2 m, ICP
    # from the true step. Each sweep's grid is fixed in its own frame, and the centroids of
    # what it cuts move with it: the pairs pull towards no motion. Measured on these 8
    # pairs: the registered step 18.8 mm RMS off with centroids, 14.7 mm with measured
    # points (the rest is the LiDAR's own columns, fixed in its frame too); in the closed
    # loop (dense canopy, seed 0) 33 against 18 mm SD per sweep.
    errors: dict[str, list[float]] = {"centroid": [], "first": []}
    for seed in range(8):
        rng = np.random.default_rng(seed)
        start = np.array([4.0 + rng.uniform(0.0, 2.0), 3.0, 0.7])
        step = np.array([rng.uniform(0.04, 0.1), 0.0, 0.0])
        first, second = (
            _raw_scan(orchard_lidar, start, seed),
            _raw_scan(orchard_lidar, start + step, seed + 10),
        )
        for name, thin in (("centroid", voxel_downsample), ("first", voxel_first_points)):
            found = icp(
                thin(second, 0.2),
                thin(first, 0.2),
                np.eye(3),
                step,
                max_iterations=30,
                max_correspondence_m=0.5,
                levelled=True,
            )
            errors[name].append(float(found.translation_m[0] - step[0]))
    rms = {name: float(np.sqrt(np.mean(np.square(e)))) for name, e in errors.items()}
    assert rms["first"] < 0.85 * rms["centroid"]
    assert rms["first"] < 0.017


def test_kiss_icp_after_a_gap_deskews_each_sweep_with_its_own_motion(orchard_lidar) -> None:
    # A sensor driving down alley 0 at 1.5 m/s, swept at 10 Hz, dark from 1.0 to 3.0 s. The
    # odometry is given the true motion since the previous sweep (a perfect INS); the sweeps
    # after the gap must register as well as those before it. The ground is left out (the
    # test mesh's is a plane, whose rings move with the sensor and pull towards no motion).
    speed_mps = 1.5
    start = np.array([1.0, 3.0, 0.7])
    track = PoseTrack(lambda t: (start + np.array([speed_mps * t, 0.0, 0.0]), np.eye(3)))
    odometry = KissOdometry(voxel_m=0.5, max_range_m=50.0, min_range_m=1.0)
    rng = np.random.default_rng(0)
    errors_m = {}
    previous_end_s = None
    for end_s in [0.1 * k for k in range(1, 11)] + [3.0 + 0.1 * k for k in range(1, 9)]:
        track.stamp_s = end_s
        scan = orchard_lidar.measure(track, rng)
        above = scan.points_m[:, 2] > 0.3 - start[2]
        scan = dataclasses.replace(
            scan,
            points_m=scan.points_m[above],
            time_offset_s=np.asarray(scan.time_offset_s)[above],
        )
        moved = np.eye(4)
        if previous_end_s is not None:
            moved[0, 3] = speed_mps * (end_s - previous_end_s)
        motion = odometry.register(scan, moved)
        if motion is not None:
            errors_m[round(end_s, 1)] = float(np.linalg.norm(motion[:3, 3] - moved[:3, 3]))
        previous_end_s = end_s
    # The first registration has a one-sweep local map (7.2 cm off): from the second on. The
    # first after the gap registers onto a map 3 m behind (12 cm off here, from a perfect
    # guess; kiss_icp_ins starts again after a gap, lio_sam's graph has the IMU factor and
    # its gate); from the second after it, as before the gap.
    before = [e for t, e in errors_m.items() if 0.3 <= t <= 1.0]
    after = [e for t, e in errors_m.items() if t >= 3.2]
    # Measured: before 0.4-1.5 cm, after 0.3-1.6 cm. Deskewed with the whole 3 m of the
    # gap, the first sweep after it went smeared into the local map and the next came out
    # 14.5 cm off.
    assert max(before) < 0.03, errors_m
    assert max(after) < 0.035, errors_m


def test_kiss_icp_keeps_at_most_its_points_a_map_voxel(orchard_lidar) -> None:
    # A standing sensor in alley 0 swept five times: the same surfaces again and again, so
    # KISS-ICP's local map fills its voxels up to the cap it was given, and no further (at
    # 10 it also keeps its points sqrt(voxel^2 / cap) apart: measured 9 at most here).
    track = PoseTrack(lambda t: (np.array([1.0, 3.0, 0.7]), np.eye(3)))
    rng = np.random.default_rng(3)
    sweeps = []
    for k in range(1, 6):
        track.stamp_s = 0.1 * k
        sweeps.append(orchard_lidar.measure(track, rng))
    largest = {}
    for cap in (3, 10):
        odometry = KissOdometry(0.5, 50.0, 1.0, max_points_per_voxel=cap)
        for scan in sweeps:
            odometry.register(scan, np.eye(4))
        cloud = np.asarray(odometry._kiss.local_map.point_cloud())
        _, counts = np.unique(np.floor(cloud / 0.5).astype(np.int64), axis=0, return_counts=True)
        largest[cap] = int(counts.max())
    assert largest[3] == 3
    assert 3 < largest[10] <= 10
    # kiss_icp_ins's own cap (KISS_INS_MAX_POINTS_PER_VOXEL, whose docstring has why) and
    # its check of a cap that keeps nothing.
    assert inspect.signature(KissIcpIns).parameters["max_points_per_voxel"].default == 10
    with pytest.raises(ValueError, match="max_points_per_voxel"):
        KissIcpIns(None, max_points_per_voxel=0)  # type: ignore[arg-type]


def test_the_compiled_nearest_distances_are_the_k_d_trees() -> None:
    from scipy.spatial import cKDTree

    from nav_stack.registration.kernels import nearest_distances

    rng = np.random.default_rng(11)
    clouds = [
        rng.uniform([0, 0, 0], [30, 24, 3], (455, 3)),  # keypoints of an orchard scan
        np.column_stack([np.linspace(0, 20, 50), np.zeros(50), np.zeros(50)]),  # a line
        np.ones((7, 3)),  # one place
        rng.normal(0, 0.01, (3, 3)),
    ]
    for points in clouds:
        # Near the points, far off them (bad SAC-IA motions) and on the grid's edges.
        queries = np.vstack(
            [
                points[rng.integers(0, len(points), 500)] + rng.normal(0, 0.3, (500, 3)),
                rng.uniform(-200, 200, (500, 3)),
                points[:20],
            ]
        )
        want, _ = cKDTree(points).query(queries)
        np.testing.assert_array_equal(nearest_distances(queries, points), want)
    assert np.all(np.isinf(nearest_distances(np.zeros((4, 3)), np.zeros((0, 3)))))


def _sift_keypoints_numpy(points_m, min_scale_m=0.2, n_octaves=3, scales_per_octave=3):
    """The keypoints as NumPy found them before the compiled sums (features.sift_keypoints)."""
    from scipy.spatial import cKDTree

    from nav_stack.localization.ndt import voxel_first_indices

    found = []
    for octave in range(n_octaves):
        base_m = min_scale_m * 2.0**octave
        subset = voxel_first_indices(points_m, base_m)
        if len(subset) < 10:
            continue
        cloud, n = points_m[subset], len(subset)
        height = cloud[:, 2]
        sigmas = base_m * 2.0 ** (np.arange(scales_per_octave + 3) / scales_per_octave)
        pairs = cKDTree(cloud).query_pairs(2.0 * sigmas[-1], output_type="ndarray")
        rows = np.concatenate([pairs[:, 0], pairs[:, 1]])
        cols = np.concatenate([pairs[:, 1], pairs[:, 0]])
        gap = cloud[pairs[:, 0]] - cloud[pairs[:, 1]]
        one_way = gap[:, 0] ** 2 + gap[:, 1] ** 2 + gap[:, 2] ** 2
        squared = np.concatenate([one_way, one_way])
        smoothed = []
        for sigma in sigmas:
            half = np.exp(-0.5 * one_way / sigma**2) * (one_way <= 4.0 * sigma**2)
            weight = np.concatenate([half, half])
            total = 1.0 + np.bincount(rows, weight, minlength=n)
            weighted = np.bincount(rows, weight * height[cols], minlength=n)
            smoothed.append((height + weighted) / total)
        dog = np.diff(np.array(smoothed), axis=0)
        for s in range(1, len(dog) - 1):
            near = squared <= 4.0 * sigmas[s] ** 2
            r, c = rows[near], cols[near]
            high = dog[s - 1 : s + 2].max(axis=0)
            low = dog[s - 1 : s + 2].min(axis=0)
            around_max, around_min = high.copy(), low.copy()
            np.maximum.at(around_max, r, high[c])
            np.minimum.at(around_min, r, low[c])
            value = dog[s]
            peak = (value > 0.0) & (value >= around_max)
            pit = (value < 0.0) & (value <= around_min)
            found.append(subset[(np.abs(value) >= 0.1) & (peak | pit)])
    return np.unique(np.concatenate(found)) if found else np.zeros(0, dtype=int)


def test_the_compiled_keypoint_sums_find_the_keypoints_numpy_found(orchard_lidar) -> None:
    from nav_stack.registration.features import sift_keypoints

    rng = np.random.default_rng(4)
    clouds = [
        voxel_first_points(
            scan_from(orchard_lidar, np.array([6.0 + 2.0 * k, 3.0, 1.0]), 0.3 * k, k), 0.2
        )
        for k in range(3)
    ]
    clouds.append(rng.uniform(-10, 10, (3000, 3)))
    for cloud in clouds:
        want = _sift_keypoints_numpy(cloud)
        assert len(want) > 20
        np.testing.assert_array_equal(sift_keypoints(cloud, min_scale_m=0.2), want)


def _spfh_numpy(points_m, normal, pairs, bins=11):
    """SPFH counts as NumPy made them before the compiled loop (features._spfh)."""

    def cross(a, b):
        return np.column_stack(
            [
                a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
            ]
        )

    d = points_m[pairs[:, 1]] - points_m[pairs[:, 0]]
    d_unit = d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
    cells = []
    for a, b, d_ab in ((pairs[:, 0], pairs[:, 1], d_unit), (pairs[:, 1], pairs[:, 0], -d_unit)):
        u, nt = normal[a], normal[b]
        v = cross(u, d_ab)
        v /= np.maximum(np.linalg.norm(v, axis=1), 1e-12)[:, None]
        w = cross(u, v)
        alpha = np.einsum("ij,ij->i", v, nt)
        phi = np.einsum("ij,ij->i", u, d_ab)
        theta = np.arctan2(np.einsum("ij,ij->i", w, nt), np.einsum("ij,ij->i", u, nt))
        base = a * 3 * bins
        cells += [
            base + np.clip(((alpha + 1.0) * 0.5 * bins).astype(int), 0, bins - 1),
            base + np.clip(((phi + 1.0) * 0.5 * bins).astype(int), 0, bins - 1) + bins,
            base
            + np.clip(((theta + np.pi) / (2 * np.pi) * bins).astype(int), 0, bins - 1)
            + 2 * bins,
        ]
    counts = np.bincount(np.concatenate(cells), minlength=len(points_m) * 3 * bins)
    return counts.reshape(len(points_m), 3 * bins)


def test_the_compiled_spfh_counts_are_the_numpys(orchard_lidar) -> None:
    from scipy.spatial import cKDTree

    from nav_stack.registration.kernels import spfh_counts

    rng = np.random.default_rng(8)
    clouds = [voxel_first_points(scan_from(orchard_lidar, np.array([8.0, 3.0, 1.0]), 0.2, 1), 0.2)]
    clouds.append(rng.uniform(-3, 3, (800, 3)))
    for cloud in clouds:
        tree = cKDTree(cloud)
        normal = normals(cloud, 0.4, tree)
        pairs = tree.query_pairs(1.5, output_type="ndarray")
        want = _spfh_numpy(cloud, normal, pairs)
        assert want.sum() == 6 * len(pairs) > 0  # three angles, both directions
        got = spfh_counts(cloud, normal, pairs[:, 0].copy(), pairs[:, 1].copy(), 11)
        np.testing.assert_array_equal(got, want)
