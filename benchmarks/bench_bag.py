"""ROS 2 bags: what writing a run's bag costs, its size, and how fast a bag replays.

Issue 15's bars: writing the bag costs at most 20 % of the run's wall time without the camera,
and replay runs faster than real time. The run is ``scenarios/demo.yaml`` (field realism,
3 x 12 trees, the GNSS/INS filter, the LiDAR at 10 Hz, no camera), driven ``REPEATS`` times
without and with a bag, in alternation within one process run (so the other core's load
falls on both alike); the ratio is of the medians. Then the bag is replayed through
``gnss_ins_ekf`` (bag time / wall time).

    .venv/bin/python benchmarks/bench_bag.py
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from orchard_sim.bag.replay import replay
from orchard_sim.bag.writer import BagRecorder
from orchard_sim.config import load_scenario
from orchard_sim.harness.run import simulate

REPO = Path(__file__).resolve().parents[1]
REPEATS = 2


def main() -> None:
    scenario = load_scenario(REPO / "scenarios" / "demo.yaml")
    work = Path(tempfile.mkdtemp(prefix="bench_bag."))
    plain_s: list[float] = []
    bagged_s: list[float] = []
    sim_s = 0.0
    bag = work / "demo"
    try:
        simulate(scenario)  # warm-up: imports, first BVH
        for _ in range(REPEATS):
            tic = time.perf_counter()
            result = simulate(scenario)
            plain_s.append(time.perf_counter() - tic)
            shutil.rmtree(bag, ignore_errors=True)
            tic = time.perf_counter()
            with BagRecorder(bag, scenario.bag) as recorder:
                simulate(scenario, recorder)
            bagged_s.append(time.perf_counter() - tic)
            sim_s = float(result.truth.time_s[-1])
        size_mb = sum(p.stat().st_size for p in bag.iterdir()) / 1e6
        tic = time.perf_counter()
        replayed = replay(bag, "gnss_ins_ekf")
        replay_s = time.perf_counter() - tic
    finally:
        shutil.rmtree(work, ignore_errors=True)
    plain, bagged = float(np.median(plain_s)), float(np.median(bagged_s))
    print(f"demo run: {sim_s:.1f} s simulated, {REPEATS} runs each way")
    print(f"  without a bag: {plain:.2f} s wall (median; {', '.join(f'{t:.2f}' for t in plain_s)})")
    print(
        f"  with a bag:    {bagged:.2f} s wall (median; {', '.join(f'{t:.2f}' for t in bagged_s)})"
    )
    print(f"  writing the bag costs {100 * (bagged / plain - 1):.1f} % of the run (bar: <= 20 %)")
    print(f"  bag: {size_mb:.1f} MB, {size_mb / sim_s * 60:.0f} MB per simulated minute")
    rtf = sim_s / replay_s
    print(f"replay through gnss_ins_ekf: {replay_s:.2f} s wall, {rtf:.1f}x real time (bar: > 1)")
    print(f"  {len(replayed.estimate)} estimates")


if __name__ == "__main__":
    main()
