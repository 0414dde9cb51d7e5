"""Orchard size: build time, peak memory, physics steps/s and whole-loop RTF (issue 14's bars).

For 400, 1,600, 4,000 and 10,800 trees (a 20 ha block: 60 rows x 180 trees at 6 m x 3 m),
each in a fresh interpreter (so its peak memory is its own), prints:

- build: the layout, then everything a run builds before its first step (``Session``: the
  physics model, the LiDAR and GNSS ray caster over the whole block, the sensors), and the
  process's peak resident memory after it. Bars at 10,800 trees: <= 30 s, <= 4 GiB.
- physics: MuJoCo steps/s with the Scout driving 30 s down the middle alley at 1 m/s
  (``physics_tiling`` as ``auto`` chooses; the tiled window's compiles included), beside
  the untiled model's where it is built (up to 4,000 trees). Bar: 10,800 trees within 10 %
  of 400.
- loop: the real-time factor of a 20 s closed-loop run (``gnss_ins_ekf``, field realism,
  LiDAR 10 Hz, IMU 200 Hz, GNSS 10 Hz, wheels, no camera). Bar: within 10 % of 400 trees.

Tags are off: tag36h11 has 587 ids, a block of this size has thousands of brackets.

    .venv/bin/python benchmarks/bench_scale.py [--sizes 400,1600,4000,10800]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np

SIZES = {400: (10, 40), 1600: (20, 80), 4000: (40, 100), 10800: (60, 180)}
DRIVE_S = 30.0
LOOP_S = 20.0
UNTILED_UP_TO = 4000


def _scenario(rows: int, per_row: int, tiling: str = "auto", seconds: float = LOOP_S):
    from orchard_sim.config import Scenario

    middle = (rows - 1) // 2
    return Scenario.model_validate(
        {
            "orchard": {"n_rows": rows, "trees_per_row": per_row, "tags": {"enabled": False}},
            "route": {"alleys": [middle, middle + 1]},
            "realism": {"profile": "field"},
            "sensors": {"camera": {"enabled": False}},
            "sim": {"max_duration_s": seconds, "physics_tiling": tiling},
        }
    )


def _steps_per_s(session) -> float:
    from orchard_sim.robot.drive import Twist

    sim = session.sim
    sim.scheduler, sim.on_physics_step = None, None  # physics only
    periods = round(DRIVE_S / sim.clock.control_period_s)
    tic = time.perf_counter()
    for _ in range(periods):
        sim.step(Twist(1.0, 0.0))
    return periods * sim.clock.steps_per_control / (time.perf_counter() - tic)


def one(trees: int) -> dict[str, float]:
    """Measure one orchard size (in this interpreter)."""
    from orchard_sim.harness.run import simulate
    from orchard_sim.harness.session import Session, start_pose
    from orchard_sim.world.layout import generate_layout

    rows, per_row = SIZES[trees]
    scenario = _scenario(rows, per_row)
    tic = time.perf_counter()
    layout = generate_layout(scenario.orchard, np.random.default_rng(0))
    layout_s = time.perf_counter() - tic
    start = start_pose(layout, scenario)
    tic = time.perf_counter()
    session = Session(scenario, layout, start)
    session_s = time.perf_counter() - tic
    peak_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    out = {
        "layout_s": layout_s,
        "session_s": session_s,
        "peak_gib": peak_gib,
        "tiled": float(session.tiling is not None),
        "physics_geoms": float(session.sim.model.ngeom),
        "steps_per_s": _steps_per_s(session),
        "compiles": float(session.tiling.compiles if session.tiling else 0),
    }
    session.close()
    if trees <= UNTILED_UP_TO:
        plain = Session(_scenario(rows, per_row, "off"), layout, start)
        out["untiled_steps_per_s"] = _steps_per_s(plain)
        out["untiled_geoms"] = float(plain.sim.model.ngeom)
        plain.close()
    out["rtf"] = simulate(scenario).metrics["rtf"].value
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default=",".join(str(s) for s in SIZES))
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one is not None:
        print(json.dumps(one(args.one)))
        return
    print(
        f"{'trees':>6} {'layout s':>8} {'build s':>8} {'peak GiB':>8} {'tiled':>5} "
        f"{'geoms':>7} {'steps/s':>8} {'untiled':>8} {'compiles':>8} {'loop RTF':>8}"
    )
    rows = {}
    for trees in (int(s) for s in args.sizes.split(",")):
        done = subprocess.run(
            [sys.executable, __file__, "--one", str(trees)],
            capture_output=True,
            text=True,
            check=True,
        )
        r = json.loads(done.stdout.strip().splitlines()[-1])
        rows[trees] = r
        untiled = r.get("untiled_steps_per_s")
        print(
            f"{trees:>6} {r['layout_s']:>8.1f} {r['session_s']:>8.1f} {r['peak_gib']:>8.2f} "
            f"{'yes' if r['tiled'] else 'no':>5} {r['physics_geoms']:>7.0f} "
            f"{r['steps_per_s']:>8.0f} {'-' if untiled is None else f'{untiled:.0f}':>8} "
            f"{r['compiles']:>8.0f} {r['rtf']:>8.2f}",
            flush=True,
        )
    if 400 in rows and 10800 in rows:
        small, block = rows[400], rows[10800]
        build = block["layout_s"] + block["session_s"]
        checks = [
            ("build <= 30 s at 10,800 trees", build <= 30.0, f"{build:.1f} s"),
            ("peak <= 4 GiB at 10,800 trees", block["peak_gib"] <= 4.0, f"{block['peak_gib']:.2f}"),
            (
                "physics steps/s within 10 % of 400 trees",
                block["steps_per_s"] >= 0.9 * small["steps_per_s"],
                f"{block['steps_per_s'] / small['steps_per_s']:.2f}x",
            ),
            (
                "loop RTF within 10 % of 400 trees",
                block["rtf"] >= 0.9 * small["rtf"],
                f"{block['rtf'] / small['rtf']:.2f}x",
            ),
        ]
        for label, ok, value in checks:
            print(f"[bar {label}: {'ok' if ok else 'MISSED'} ({value})]")


if __name__ == "__main__":
    main()
