"""Physics tiles: a tiled orchard steps to the same state as the untiled one, to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from orchard_sim.config import RobotConfig, Scenario
from orchard_sim.harness.run import simulate
from orchard_sim.harness.session import Session
from orchard_sim.robot.drive import SkidSteerDrive, Twist
from orchard_sim.sim.clock import SimClock
from orchard_sim.sim.loop import Simulation
from orchard_sim.world.build import build_model, hard_geom_kinds
from orchard_sim.world.geometry import static_primitives
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.tiling import PhysicsTiles, TiledPhysics
from tests.conftest import small_orchard


def _drive(layout, start, tile_m: float | None, commands) -> Simulation:
    cfg = RobotConfig()
    clock = SimClock(0.002, 50.0)
    tiling = None
    if tile_m is None:
        model = build_model(layout, cfg, start)
    else:
        tiles = PhysicsTiles(static_primitives(layout), tile_m)
        tiling = TiledPhysics(tiles, lambda static: build_model(layout, cfg, start, static=static))
        model = tiling.model_for(np.array(start[:2]))
    sim = Simulation(
        model,
        clock,
        SkidSteerDrive(cfg, clock.control_period_s),
        layout.terrain,
        hard_kinds=hard_geom_kinds(model, layout),
        tiling=tiling,
        kinds_of=lambda m: hard_geom_kinds(m, layout),
    )
    sim.reset(start)
    for command in commands:
        sim.step(command)
    return sim


def test_driving_into_trees_across_tiles_gives_the_untiled_truth_to_the_bit() -> None:
    layout = generate_layout(
        small_orchard(n_rows=3, trees_per_row=8, terrain={"roughness_m": 0.03}),
        np.random.default_rng(0),
    )
    start = (-3.0, 0.0, 0.0)  # on row 0's line, facing its anchor post and first trunk
    # Into the first trunk, back off, swing into the alley and weave along it: 5 m tiles make
    # the window move a dozen times, some of them with the robot in contact.
    commands = [Twist(0.5, 0.0)] * 150 + [Twist(-0.5, 0.0)] * 60 + [Twist(0.6, 0.9)] * 80
    commands += [Twist(1.0, 0.4 * np.sin(0.05 * k)) for k in range(900)]
    plain = _drive(layout, start, None, commands)
    tiled = _drive(layout, start, 5.0, commands)
    assert tiled.tiling is not None and tiled.tiling.compiles >= 6
    assert tiled.model.ngeom < plain.model.ngeom / 4
    a, b = plain.truth(), tiled.truth()
    assert np.linalg.norm(a.position_m[-1, :2] - a.position_m[0, :2]) > 10.0
    np.testing.assert_array_equal(a.position_m, b.position_m)
    np.testing.assert_array_equal(a.quat_wxyz, b.quat_wxyz)
    np.testing.assert_array_equal(a.wheel_speeds_radps, b.wheel_speeds_radps)
    assert plain.collisions >= 1
    assert tiled.collisions == plain.collisions
    assert tiled.collisions_by_kind == plain.collisions_by_kind


def test_a_geom_too_big_for_the_tiles_is_refused() -> None:
    layout = generate_layout(small_orchard(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="cannot keep it in the physics"):
        PhysicsTiles(static_primitives(layout), tile_m=1.0)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_closed_loop_run_with_every_sensor_is_the_same_tiled(seed: int, monkeypatch) -> None:
    base = {
        "seed": seed,
        "orchard": {"n_rows": 3, "trees_per_row": 14, "terrain": {"roughness_m": 0.02}},
        "route": {"alleys": [0, 1]},
        "realism": {"profile": "field"},
        "sim": {"max_duration_s": 60.0},
    }
    compiled: list[tuple[int, int]] = []
    model_for = TiledPhysics.model_for

    def counted(self: TiledPhysics, xy_m: np.ndarray):
        model = model_for(self, xy_m)
        if model is not None:
            compiled.append(self.tile)
        return model

    monkeypatch.setattr(TiledPhysics, "model_for", counted)
    runs = {}
    for tiling in ("off", "on"):
        sim = {**base["sim"], "physics_tiling": tiling}
        scenario = Scenario.model_validate({**base, "sim": sim})
        runs[tiling] = simulate(scenario)
    off, on = runs["off"], runs["on"]
    assert off.metrics["distance_driven_m"].value > 40.0
    assert len(set(compiled)) >= 3  # the window moved (20 m tiles, 42 m rows)
    np.testing.assert_array_equal(off.truth.position_m, on.truth.position_m)
    for name in ("lidar", "gnss", "imu"):
        assert len(off.sensor_log.readings[name]) == len(on.sensor_log.readings[name]) > 0
    np.testing.assert_array_equal(
        off.sensor_log.readings["lidar"][-1].points_m, on.sensor_log.readings["lidar"][-1].points_m
    )
    for key, metric in off.metrics.items():
        if key != "rtf" and metric.unit != "ms":  # wall times are not results
            np.testing.assert_array_equal(metric.value, on.metrics[key].value, err_msg=key)


def test_auto_tiles_only_large_orchards() -> None:
    small = Scenario.model_validate({"orchard": {"n_rows": 3, "trees_per_row": 6}})
    session = Session(small, generate_layout(small.orchard, np.random.default_rng(0)), (-3, 3, 0))
    try:
        assert session.tiling is None
    finally:
        session.close()


def test_the_camera_of_a_tiled_orchard_sees_the_whole_block() -> None:
    base = {
        "orchard": {"n_rows": 3, "trees_per_row": 10},
        "route": {"alleys": [0]},
        "realism": {"profile": "field"},  # a field camera renders every frame
        "sensors": {"camera": {"enabled": True, "rate_hz": 5.0, "width_px": 320, "height_px": 240}},
    }
    images = {}
    for tiling in ("off", "on"):
        scenario = Scenario.model_validate({**base, "sim": {"physics_tiling": tiling}})
        layout = generate_layout(scenario.orchard, np.random.default_rng(0))
        session = Session(scenario, layout, (-3.0, 3.0, 0.0))
        frames = []
        try:
            assert (session.tiling is not None) == (tiling == "on")
            for _ in range(100):  # 2 s at 0.8 m/s
                for delivery in session.step(Twist(0.8, 0.0)):
                    if delivery.name == "camera" and delivery.reading is not None:
                        frames.append(delivery.reading.image_rgb.copy())
        finally:
            session.close()
        images[tiling] = frames
    assert len(images["off"]) >= 8
    assert len(images["on"]) == len(images["off"])
    for plain, tiled in zip(images["off"], images["on"], strict=True):
        np.testing.assert_array_equal(plain, tiled)
    # Trees, not sky: the frames show the orchard the physics window leaves out.
    assert np.std(images["on"][-1]) > 10.0
