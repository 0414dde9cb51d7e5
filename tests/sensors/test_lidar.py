"""LiDAR: geometry, channel pattern, motion distortion, porosity, never seeing itself."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nav_stack.messages import Extrinsics
from orchard_sim.config import CanopyConfig, LidarConfig, Scenario
from orchard_sim.harness.run import simulate
from orchard_sim.sensors.lidar import PRESETS, Lidar
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.mesh import static_mesh
from tests.conftest import small_orchard
from tests.sensors.stubs import PoseTrack, mesh_scene, still

IDENTITY = Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))


def wall(x_m: float) -> trimesh.Trimesh:
    """A wall facing -x at ``x_m``, 40 m wide and 20 m high."""
    box = trimesh.creation.box(extents=(0.2, 40.0, 20.0))
    box.apply_translation((x_m + 0.1, 0.0, 0.0))
    return box


def make_lidar(scene, **cfg) -> Lidar:
    return Lidar(LidarConfig(**cfg), CanopyConfig(), SceneRaycaster(scene), IDENTITY)


def scan_at(lidar: Lidar, track: PoseTrack, stamp_s: float, seed: int = 0):
    track.stamp_s = stamp_s
    return lidar.measure_labelled(track, np.random.default_rng(seed))


def test_ranges_to_a_wall_match_geometry_within_the_noise() -> None:
    lidar = make_lidar(mesh_scene((wall(5.0), GeomCategory.OBSTACLE)), dropout_probability=0.0)
    scan, labels = scan_at(lidar, still((0.0, 0.0, 0.0)), 0.1)
    elevation = np.arcsin(lidar.directions[:, 2])
    direction = scan.points_m / scan.range_m[:, None]
    expected = 5.0 / direction[:, 0]
    residual = scan.range_m - expected
    # 3 cm range noise: over ~9,000 returns the mean is within 2 mm, the SD within 5 %.
    assert abs(residual.mean()) < 0.002
    assert residual.std() == pytest.approx(0.03, rel=0.05)
    assert np.all(labels.category == GeomCategory.OBSTACLE)
    # Only the forward half (|azimuth| < 90 deg) sees the wall.
    assert np.all(np.cos(scan.azimuth_rad) > 0)
    assert np.abs(elevation).max() <= np.radians(15.0) + 1e-9


def test_range_to_a_cylinder_and_a_box() -> None:
    cylinder = trimesh.creation.cylinder(radius=0.5, height=4.0, sections=64)
    cylinder.apply_translation((0.0, 8.0, 0.0))
    box = trimesh.creation.box(extents=(1.0, 1.0, 4.0))
    box.apply_translation((-6.5, 0.0, 0.0))
    scene = mesh_scene((cylinder, GeomCategory.TREE), (box, GeomCategory.OBSTACLE))
    lidar = make_lidar(scene, dropout_probability=0.0, range_noise_m=0.0)
    scan, labels = scan_at(lidar, still((0.0, 0.0, 0.0)), 0.1)
    flat = scan.ring == 7  # the +-1 deg rings are nearly horizontal
    tree = flat & (labels.category == GeomCategory.TREE)
    horizontal = scan.range_m[tree] * np.cos(np.radians(1.0))
    assert horizontal.min() == pytest.approx(7.5, abs=0.01)
    obstacle = flat & (labels.category == GeomCategory.OBSTACLE)
    assert (scan.range_m[obstacle] * np.cos(np.radians(1.0))).min() == pytest.approx(6.0, abs=0.01)


def test_ring_azimuth_and_timing_follow_the_vlp16_preset() -> None:
    lidar = make_lidar(mesh_scene((wall(5.0), GeomCategory.OBSTACLE)))
    pattern = PRESETS["vlp16"]
    assert pattern.elevation_deg[:4] == (-15.0, 1.0, -13.0, 3.0)
    elevation = np.degrees(np.arcsin(lidar.directions[:, 2]))
    for ring in range(16):
        np.testing.assert_allclose(elevation[lidar.ring == ring], -15.0 + 2.0 * ring, atol=1e-9)
    azimuth = np.degrees(lidar.azimuth_rad[lidar.ring == 0])
    np.testing.assert_allclose(np.diff(azimuth), 0.2, atol=1e-9)
    assert len(lidar.directions) == 28_800
    assert lidar.time_offset_s.min() == 0.0 and lidar.time_offset_s.max() < 0.1
    # Lasers of one column fire 2.304 us apart in the interleaved order.
    np.testing.assert_allclose(np.diff(lidar.time_offset_s[:16]), 2.304e-6)
    assert len(PRESETS["hdl32"].elevation_deg) == 32


def test_a_moving_robot_sees_a_distorted_scan() -> None:
    speed = 1.5
    track = PoseTrack(lambda t: (np.array([speed * t, 0.0, 0.0]), np.eye(3)))
    lidar = make_lidar(
        mesh_scene((wall(10.0), GeomCategory.OBSTACLE)), dropout_probability=0.0, range_noise_m=0.0
    )
    scan, _ = scan_at(lidar, track, 0.2)  # the sweep from 0.1 s to 0.2 s
    forward = (scan.ring == 7) & (np.cos(scan.azimuth_rad) > np.cos(np.radians(1.0)))
    first = forward & (scan.time_offset_s < 0.01)
    last = forward & (scan.time_offset_s > 0.09)
    # Straight ahead at the start of the sweep and again at its end: the robot has come
    # 0.1 s x 1.5 m/s closer. The group pose holds for 1.1 ms (1.7 mm at 1.5 m/s).
    x_first = scan.points_m[first, 0].mean()
    x_last = scan.points_m[last, 0].mean()
    assert x_first - x_last == pytest.approx(speed * 0.1, abs=0.005)
    predicted = 10.0 - speed * (0.1 + scan.time_offset_s[forward])
    np.testing.assert_allclose(scan.points_m[forward, 0], predicted, atol=0.003)


def test_porous_canopy_lets_the_trellis_show_through() -> None:
    layout = generate_layout(small_orchard(n_rows=4, trees_per_row=12), np.random.default_rng(0))
    caster = SceneRaycaster(static_mesh(layout))
    lane = layout.lanes[1]
    position = (*lane.points_xy_m[len(lane.points_xy_m) // 2], 0.49)
    fractions = {}
    for porosity in (0.0, 0.35, 1.0):
        lidar = Lidar(LidarConfig(), CanopyConfig(porosity=porosity), caster, IDENTITY)
        _, labels = scan_at(lidar, still(position), 0.1, seed=3)
        counts = np.bincount(labels.category, minlength=8) / len(labels.category)
        fractions[porosity] = counts
    canopy, solid = GeomCategory.CANOPY, [GeomCategory.TREE, GeomCategory.POST]
    assert fractions[1.0][canopy] == 0.0
    assert fractions[0.0][canopy] > fractions[0.35][canopy] > 0.0
    assert sum(fractions[0.35][c] for c in solid) > sum(fractions[0.0][c] for c in solid)


def test_the_robot_never_sees_itself_in_a_full_run() -> None:
    scenario = Scenario.model_validate(
        {
            "orchard": {"n_rows": 3, "trees_per_row": 4},
            "route": {"alleys": [0]},
            "sensors": {"imu": {"enabled": False}, "gnss": {"enabled": False}},
            "sim": {"max_duration_s": 3.0},
            "nav": {"localizer": "oracle"},
        }
    )
    result = simulate(scenario)
    scans = result.sensor_log.readings["lidar"]
    assert len(scans) == 30  # 10 Hz for 3 s, no latency
    for scan in scans:
        p = scan.points_m
        # The Scout's body relative to the LiDAR: 0.93 x 0.70 m, below the sensor.
        inside = (p[:, 0] > -0.7) & (p[:, 0] < 0.3) & (np.abs(p[:, 1]) < 0.4) & (p[:, 2] < 0.0)
        assert not inside.any()
        assert scan.range_m.min() >= 0.3


def test_c16_fires_its_lasers_evenly_over_the_firing_cycle_unlike_the_vlp16() -> None:
    c16, vlp16 = PRESETS["c16"], PRESETS["vlp16"]
    assert c16.elevation_deg == vlp16.elevation_deg  # the same interleaved order
    assert c16.firing_interval_s * 16 == pytest.approx(55.296e-6, rel=1e-12)
    assert vlp16.firing_interval_s == pytest.approx(2.304e-6, rel=1e-12)
    assert list(c16.ring[:4]) == [0, 8, 1, 9]  # -15, +1, -13, +3 degrees


@pytest.mark.parametrize("profile", ["ideal", "field"])
def test_scans_and_truth_are_the_same_on_one_thread_and_on_two(
    profile: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    scenario = Scenario.model_validate(
        {
            "orchard": {"n_rows": 3, "trees_per_row": 6},
            "route": {"alleys": [0]},
            "realism": {"profile": profile},
            "sim": {"max_duration_s": 1.5},
            "nav": {"localizer": "oracle"},
        }
    )
    runs = []
    for threads in ("1", "2"):
        monkeypatch.setenv("ORCHARD_SIM_THREADS", threads)
        runs.append(simulate(scenario))
    one, two = runs
    assert one.sensor_log.readings["lidar"] and one.sensor_log.readings["gnss"]
    for name in ("lidar", "gnss"):
        for a, b in zip(one.sensor_log.readings[name], two.sensor_log.readings[name], strict=True):
            fields = (
                ("points_m", "range_m", "intensity")
                if name == "lidar"
                else ("latitude_deg", "longitude_deg", "quality", "satellites_used")
            )
            for field in fields:
                x, y = getattr(a, field, None), getattr(b, field, None)
                assert (x is None) == (y is None)
                if x is not None:
                    np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(one.truth.position_m, two.truth.position_m)


def test_a_coherent_canopy_cast_is_the_same_cut_into_blocks_as_in_one() -> None:
    # With no draws, each thread takes its block of rays through all its canopy passes
    # (SceneRaycaster.cast): the hits must be those of one thread, ray by ray, however cut.
    layout = generate_layout(small_orchard(n_rows=4, trees_per_row=12), np.random.default_rng(0))
    scene = static_mesh(layout)
    lane = layout.lanes[1].points_xy_m
    rng = np.random.default_rng(4)
    n = 10_001  # three uneven blocks on three threads
    origins = np.column_stack(
        [rng.uniform(lane[:, 0].min(), lane[:, 0].max(), n), np.full(n, lane[0, 1]), np.ones(n)]
    )
    directions = rng.normal(size=(n, 3)) * [1.0, 1.0, 0.3]
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    one, three = SceneRaycaster(scene, threads=1), SceneRaycaster(scene, threads=3)
    shift = rng.normal(0.0, 0.05, (one.n_clusters, 3))
    for porosity, cell_m in ((0.35, 0.2), (0.0, None)):
        a, b = (
            caster.cast(
                origins,
                directions,
                60.0,
                porosity,
                canopy_cell_m=cell_m,
                canopy_shift_m=shift if cell_m else None,
            )
            for caster in (one, three)
        )
        np.testing.assert_array_equal(a.distance_m, b.distance_m)
        np.testing.assert_array_equal(a.face, b.face)
        np.testing.assert_array_equal(a.leaf_layers, b.leaf_layers)
        if porosity > 0.0:
            assert np.count_nonzero(a.leaf_layers > 1) > 100  # rays went on through leaves
    three.close()


def test_the_compiled_canopy_hash_is_place_uniform() -> None:
    from orchard_sim.seeding import place_uniform
    from orchard_sim.sensors.raycast_kernel import place_uniform4

    rng = np.random.default_rng(5)
    cells = rng.integers(-(10**6), 10**6, size=(500, 3))
    cluster = rng.integers(0, 10**5, size=500).astype(np.uint64)
    expected = place_uniform(cells[:, 0], cells[:, 1], cells[:, 2], cluster)
    got = [place_uniform4(*c, k) for c, k in zip(cells, cluster, strict=True)]
    np.testing.assert_array_equal(got, expected)
    assert 0.45 < float(np.mean(expected)) < 0.55


def test_an_empty_embree_scene_hits_nothing() -> None:
    from orchard_sim.sensors.embree_scene import EmbreeTriangles

    scene = EmbreeTriangles(np.zeros((0, 3, 3)), threads=2)
    n = 5000  # enough rays for two blocks
    t, face = scene.first_hits(
        np.zeros((n, 3), np.float32),
        np.tile(np.float32([1.0, 0.0, 0.0]), (n, 1)),
        np.full(n, 7.5, np.float32),
    )
    assert np.all(face == -1) and np.all(t == 7.5)
    scene.close()


def test_tracing_leaves_the_callers_ranges_as_they_were() -> None:
    from orchard_sim.sensors.embree_scene import EmbreeTriangles

    wall = np.array([[[5.0, -1.0, -1.0], [5.0, 1.0, -1.0], [5.0, 0.0, 1.0]]], np.float32)
    scene = EmbreeTriangles(wall, threads=2)
    n = 5000  # two blocks
    ranges = np.full(n, 10.0, np.float32)
    t, face = scene.first_hits(
        np.zeros((n, 3), np.float32), np.tile(np.float32([1.0, 0.0, 0.0]), (n, 1)), ranges
    )
    # Embree picks its kernels for the CPU at hand, and they round the hit differently: 5.0
    # where this was written, 4.9999995 (one float32 step short) on an AVX2-only machine.
    assert np.all(face == 0)
    np.testing.assert_allclose(t, 5.0, rtol=3e-7)
    assert np.all(ranges == 10.0)  # embreex alone writes the hits into them
    scene.close()


def test_work_cut_into_blocks_is_joined_back_in_order() -> None:
    from orchard_sim.sensors.blocks import BlockRunner

    runner = BlockRunner(3)
    assert runner.blocks(10, 4) == [(0, 5), (5, 10)]  # two blocks of at least 4
    assert runner.blocks(3, 4) == [(0, 3)]  # too few to share
    assert runner.blocks(12_000, 1000) == [(0, 4000), (4000, 8000), (8000, 12_000)]
    values = np.arange(12_000) * 0.5
    joined = runner.concatenated(
        lambda first, stop: (values[first:stop] ** 2, np.arange(first, stop)), 12_000, 1000
    )
    np.testing.assert_array_equal(joined[0], values**2)
    np.testing.assert_array_equal(joined[1], np.arange(12_000))
    assert runner.run(lambda first, stop: (first, stop), 12_000, 1000) == [
        (0, 4000),
        (4000, 8000),
        (8000, 12_000),
    ]
    runner.close()


@pytest.mark.parametrize("value", ["abc", "0", "-2", "1.5"])
def test_a_bad_threads_setting_is_refused_naming_the_variable(
    value: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from orchard_sim.config import ScenarioError
    from orchard_sim.sensors.embree_scene import run_threads

    monkeypatch.setenv("ORCHARD_SIM_THREADS", value)
    with pytest.raises(ScenarioError, match=r"ORCHARD_SIM_THREADS = .*whole number >= 1"):
        run_threads()
    monkeypatch.setenv("ORCHARD_SIM_THREADS", "3")
    assert run_threads() == 3
