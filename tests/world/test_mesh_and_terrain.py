"""The ray caster (Embree on the mesh) matches MuJoCo's own ray casts; terrain matches too."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from orchard_sim.config import RobotConfig
from orchard_sim.robot.scout import ROBOT_PREFIX
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.world.build import build_model, geom_categories
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.mesh import static_mesh
from tests.conftest import small_orchard


def cast_both(layout, origins: np.ndarray, directions: np.ndarray):
    model = build_model(layout, RobotConfig(), start_xy_yaw=(-50.0, -50.0, 0.0))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    robot = model.body(f"{ROBOT_PREFIX}base_link").id
    geom_id = np.zeros(1, dtype=np.int32)
    mj_dist = np.full(len(origins), np.inf)
    mj_geom = np.full(len(origins), -1)
    for i, (o, d) in enumerate(zip(origins, directions, strict=True)):
        dist = mujoco.mj_ray(model, data, o, d, None, 1, robot, geom_id)
        if dist >= 0:
            mj_dist[i], mj_geom[i] = dist, geom_id[0]
    # The production caster (Embree), without porosity: every leaf is a hit.
    hits = SceneRaycaster(static_mesh(layout)).cast(origins, directions, 1000.0)
    return model, mj_dist, mj_geom, hits


@pytest.mark.parametrize("terrain", [{}, {"roughness_m": 0.03}])
def test_mesh_and_mujoco_agree_on_rays(terrain: dict) -> None:
    layout = generate_layout(small_orchard(terrain=terrain), np.random.default_rng(2))
    rng = np.random.default_rng(0)
    n = 3000
    # A LiDAR-like fan from points along alley 0 at sensor height.
    lane = layout.lanes[0].points_xy_m
    base = lane[rng.integers(0, len(lane), n)]
    origins = np.column_stack([base, np.full(n, 0.5)])
    azimuth = rng.uniform(-np.pi, np.pi, n)
    elevation = np.radians(rng.uniform(-15.0, 15.0, n))
    directions = np.column_stack(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )
    model, mj_dist, mj_geom, hits = cast_both(layout, origins, directions)
    tm_dist = hits.distance_m
    both = np.isfinite(mj_dist) & np.isfinite(tm_dist)
    gap = np.abs(np.where(both, mj_dist, 0.0) - np.where(both, tm_dist, 0.0))
    agree = both & (gap < 0.05)
    # Same hit-or-miss, same distance within 5 cm, on at least 99 % of the rays.
    same_miss = ~np.isfinite(mj_dist) & ~np.isfinite(tm_dist)
    assert (agree | same_miss).mean() >= 0.99
    categories = geom_categories(model)
    assert (categories[mj_geom[agree]] == hits.category[agree]).mean() >= 0.99


def test_terrain_height_matches_the_heightfield() -> None:
    layout = generate_layout(
        small_orchard(terrain={"roughness_m": 0.05, "slope_along_rows_deg": 3.0}),
        np.random.default_rng(1),
    )
    model = build_model(layout, RobotConfig(), start_xy_yaw=(-50.0, -50.0, 0.0))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(3)
    lo = layout.terrain.origin_xy_m + 1.0
    hi = lo + np.asarray(layout.terrain.size_xy_m) - 2.0
    xy = rng.uniform(lo, hi, size=(300, 2))
    ground_group = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
    geom_id = np.zeros(1, dtype=np.int32)
    errors = []
    for x, y in xy:
        dist = mujoco.mj_ray(
            model,
            data,
            np.array([x, y, 20.0]),
            np.array([0.0, 0.0, -1.0]),
            ground_group,
            1,
            -1,
            geom_id,
        )
        errors.append((20.0 - dist) - float(layout.terrain.height_at(np.array([x, y]))))
    # Bilinear interpolation vs MuJoCo's two triangles per cell: a few mm on 5 cm roughness.
    assert np.max(np.abs(errors)) < 0.01


def test_terrain_roughness_and_slope_are_as_configured() -> None:
    cfg = small_orchard(
        n_rows=6, trees_per_row=20, terrain={"roughness_m": 0.04, "slope_across_rows_deg": 5.0}
    )
    terrain = generate_layout(cfg, np.random.default_rng(0)).terrain
    n_y, n_x = terrain.heights_m.shape
    y = terrain.origin_xy_m[1] + terrain.resolution_m * np.arange(n_y)
    fit = np.polyfit(np.repeat(y, n_x), terrain.heights_m.ravel(), 1)
    assert np.degrees(np.arctan(fit[0])) == pytest.approx(5.0, abs=0.2)
    detrended = terrain.heights_m.ravel() - np.polyval(fit, np.repeat(y, n_x))
    assert detrended.std() == pytest.approx(0.04, rel=0.1)


def test_trees_and_posts_stand_on_the_ground() -> None:
    layout = generate_layout(small_orchard(terrain={"roughness_m": 0.05}), np.random.default_rng(1))
    terrain = layout.terrain
    np.testing.assert_allclose(
        layout.tree_base_xyz_m[:, 2], terrain.height_at(layout.tree_base_xyz_m[:, :2])
    )
    np.testing.assert_allclose(
        layout.post_base_xyz_m[:, 2], terrain.height_at(layout.post_base_xyz_m[:, :2])
    )
