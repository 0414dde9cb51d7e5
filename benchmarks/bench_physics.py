"""Physics and build speed of a 10-row x 40-tree orchard with full canopy (issue 2's bars).

Prints: orchard build time (layout + MuJoCo model + static mesh), and physics steps per
second with the Scout driving down an alley, on flat ground and on a rough heightfield.
Bars: build < 5 s; >= 30,000 steps/s flat; >= 20,000 steps/s rough. Single thread.

    make bench        # or: .venv/bin/python benchmarks/bench_physics.py
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from orchard_sim.config import OrchardConfig, RobotConfig, TerrainConfig
from orchard_sim.robot.drive import SkidSteerDrive, Twist
from orchard_sim.world.build import build_model
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.mesh import static_mesh

N_STEPS = 20_000
STEPS_PER_CONTROL = 10
REPEATS = 3


def build(terrain: TerrainConfig) -> tuple[float, float, float, mujoco.MjModel, int]:
    cfg = OrchardConfig(n_rows=10, trees_per_row=40, terrain=terrain)
    t0 = time.perf_counter()
    layout = generate_layout(cfg, np.random.default_rng(0))
    t1 = time.perf_counter()
    lane = layout.lanes[4]
    start = (*lane.points_xy_m[0], float(lane.heading_rad[0]))
    model = build_model(layout, RobotConfig(), start)
    t2 = time.perf_counter()
    mesh = static_mesh(layout)
    t3 = time.perf_counter()
    return t1 - t0, t2 - t1, t3 - t2, model, len(mesh.mesh.faces)


def steps_per_second(model: mujoco.MjModel) -> float:
    data = mujoco.MjData(model)
    drive = SkidSteerDrive(RobotConfig(), 0.02)
    best = 0.0
    for _ in range(REPEATS):
        mujoco.mj_resetData(model, data)
        mujoco.mj_forward(model, data)
        drive.reset()
        t0 = time.perf_counter()
        for i in range(0, N_STEPS, STEPS_PER_CONTROL):
            # 50 Hz control: cruise at 1 m/s with a gentle weave, 10 physics steps per command.
            data.ctrl[:] = drive.command(Twist(1.0, 0.1 * np.sin(i * 0.002)))
            mujoco.mj_step(model, data, nstep=STEPS_PER_CONTROL)
        best = max(best, N_STEPS / (time.perf_counter() - t0))
    return best


def main() -> None:
    print(f"mujoco {mujoco.__version__}; {N_STEPS} steps x {REPEATS}, best of {REPEATS}")
    for label, terrain, bar in (
        ("flat", TerrainConfig(), 30_000),
        ("rough 3 cm RMS", TerrainConfig(roughness_m=0.03), 20_000),
    ):
        t_layout, t_model, t_mesh, model, n_faces = build(terrain)
        total = t_layout + t_model + t_mesh
        sps = steps_per_second(model)
        print(
            f"{label:>15}: build {total:.2f} s (layout {t_layout:.2f}, model {t_model:.2f}, "
            f"mesh {t_mesh:.2f}; {model.ngeom} geoms, {n_faces} faces) "
            f"[bar < 5 s: {'ok' if total < 5 else 'MISSED'}]; "
            f"physics {sps:,.0f} steps/s [bar >= {bar:,}: {'ok' if sps >= bar else 'MISSED'}]"
        )


if __name__ == "__main__":
    main()
