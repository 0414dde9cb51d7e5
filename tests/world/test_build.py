"""The MuJoCo model: compiles, steps without warnings, is deterministic, groups geoms."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from orchard_sim.config import ObstacleConfig, RobotConfig, ScenarioError
from orchard_sim.robot.scout import ROBOT_PREFIX, scene_xml_path
from orchard_sim.world.build import build_model, build_spec, geom_categories
from orchard_sim.world.geometry import MUJOCO_GROUP, GeomCategory
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.obstacles import place_obstacles
from tests.conftest import small_orchard

ORCHARDS = {
    "flat": {},
    "rough": {"terrain": {"roughness_m": 0.04}},
    "sloped": {"terrain": {"slope_along_rows_deg": 4.0, "slope_across_rows_deg": -2.0}},
    "curved": {"row_curvature_per_m": 0.01, "row_heading_deg": 35.0},
    "sparse": {"missing_tree_probability": 0.3, "tags": {"enabled": False}},
}

OBSTACLES = [
    {"alley": 0, "along_m": 9.0, "kind": "cylinder"},
    {"alley": 1, "along_m": 3.0, "kind": "person", "path": [{"along_m": 9.0}]},
]


def step_randomly(model: mujoco.MjModel, seconds: float, seed: int) -> mujoco.MjData:
    """Step under random wheel-speed commands, changed every 0.1 s."""
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    steps_per_change = int(0.1 / model.opt.timestep)
    for _ in range(int(seconds / 0.1)):
        data.ctrl[:] = rng.uniform(-6.0, 6.0, model.nu)
        mujoco.mj_step(model, data, nstep=steps_per_change)
    return data


def assert_no_warnings(data: mujoco.MjData) -> None:
    raised = [mujoco.mjtWarning(i).name for i, w in enumerate(data.warning) if w.number]
    assert raised == []


def test_scout_scene_compiles_and_steps_without_warnings() -> None:
    model = mujoco.MjModel.from_xml_path(str(scene_xml_path()))
    data = step_randomly(model, 1.0, seed=0)
    assert_no_warnings(data)
    assert np.all(np.isfinite(data.qpos))


@pytest.mark.parametrize("name", [*sorted(ORCHARDS), "obstacles"])
def test_generated_orchards_compile_and_step_without_warnings(name: str) -> None:
    layout = generate_layout(small_orchard(**ORCHARDS.get(name, {})), np.random.default_rng(3))
    course = None
    if name == "obstacles":  # a standing cylinder and a walking person (a mocap body)
        specs = tuple(ObstacleConfig.model_validate(o) for o in OBSTACLES)
        layout, course = place_obstacles(layout, specs)
    model = build_model(layout, RobotConfig(), course=course)
    data = step_randomly(model, 1.0, seed=1)
    assert_no_warnings(data)
    base = model.body(f"{ROBOT_PREFIX}base_link").id
    # Still upright and on the ground after a second of random driving.
    assert data.xmat[base].reshape(3, 3)[2, 2] > 0.9
    ground = float(layout.terrain.height_at(data.xpos[base][:2]))
    assert 0.15 < data.xpos[base][2] - ground < 0.32


def test_same_seed_same_model_different_seed_different() -> None:
    cfg = small_orchard(terrain={"roughness_m": 0.02})
    models = [
        build_spec(generate_layout(cfg, np.random.default_rng(seed))).compile()
        for seed in (4, 4, 5)
    ]
    fields = ("geom_pos", "geom_size", "geom_quat", "hfield_data", "tex_data", "geom_type")
    for field in fields:
        np.testing.assert_array_equal(getattr(models[0], field), getattr(models[1], field))
    assert not np.array_equal(models[0].geom_pos, models[2].geom_pos)


def test_geom_groups_and_categories(small_layout) -> None:
    model = build_model(small_layout)
    categories = geom_categories(model)
    counts = np.bincount(categories, minlength=len(GeomCategory))
    assert counts[GeomCategory.GROUND] == 1
    assert counts[GeomCategory.TREE] == 3 * small_layout.n_trees  # trunk + two leaders
    assert counts[GeomCategory.CANOPY] == len(small_layout.canopy.tree)
    assert counts[GeomCategory.WIRE] == len(small_layout.wires.row)
    assert counts[GeomCategory.TAG] == len(small_layout.tags.tag_id)
    for category in GeomCategory:
        groups = set(model.geom_group[categories == category].tolist())
        assert groups <= {MUJOCO_GROUP[category]}
    # All static geometry is in the world body; leaves and wires never collide.
    static = categories != GeomCategory.ROBOT
    assert set(model.geom_bodyid[static].tolist()) == {0}
    soft = (categories == GeomCategory.CANOPY) | (categories == GeomCategory.WIRE)
    assert not model.geom_contype[soft].any() and not model.geom_conaffinity[soft].any()


def test_sleeping_is_enabled(small_layout) -> None:
    model = build_model(small_layout)
    assert model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP


def test_scout_mass_inertia_and_mount_points(small_layout) -> None:
    model = build_model(small_layout)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    base = model.body(f"{ROBOT_PREFIX}base_link").id
    assert model.body_subtreemass[base] == pytest.approx(62.0, abs=0.5)
    # The chassis inertia is computed from its box, I_zz = m (a^2 + b^2) / 12, plus a little
    # from the LiDAR and mast geoms. body_inertia holds principal moments in any order.
    box_izz = 48.9 * (0.93**2 + 0.44**2) / 12.0
    box_ixx = 48.9 * (0.44**2 + 0.215**2) / 12.0
    moments = np.sort(model.body_inertia[base])
    assert moments[-1] == pytest.approx(box_izz, rel=0.05)
    assert moments[0] == pytest.approx(box_ixx, rel=0.1)
    lidar = model.site(f"{ROBOT_PREFIX}lidar")
    np.testing.assert_allclose(lidar.pos, [0.20, 0.0, 0.25])
    for name in ("imu", "gnss_antenna", "front_camera"):
        assert model.site(f"{ROBOT_PREFIX}{name}").id >= 0
    assert model.camera(f"{ROBOT_PREFIX}front_camera").id >= 0
    wheel = model.geom(f"{ROBOT_PREFIX}tyre_side_front_left")
    assert wheel.size[0] == pytest.approx(0.165)
    fl = model.body(f"{ROBOT_PREFIX}wheel_front_left").pos
    rr = model.body(f"{ROBOT_PREFIX}wheel_rear_right").pos
    assert fl[0] - rr[0] == pytest.approx(0.498)
    assert fl[1] - rr[1] == pytest.approx(0.582)


def test_an_orchard_with_more_tags_than_tag36h11_has_ids_is_refused_by_name() -> None:
    # 10 rows of 60 trees: 360 brackets at 5 m, 720 tags; tag36h11 has 587 ids. The layout
    # itself is fine (the ray caster does not need ids); the model, which prints them, is not.
    layout = generate_layout(small_orchard(n_rows=10, trees_per_row=60), np.random.default_rng(0))
    assert len(layout.tags.tag_id) == 720
    with pytest.raises(ScenarioError, match=r"orchard\.tags: 360 brackets need 720 tag ids"):
        build_model(layout)
