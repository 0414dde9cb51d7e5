"""Sweep throughput: 2 local workers against 1 on a 10-run sweep (issue 14's bar: >= 1.8x).

Ten seeds of a short LiDAR run (a 4 x 10 orchard, field realism, ``gnss_ins_ekf``, 12 s
simulated, LiDAR 10 Hz, IMU 200 Hz, GNSS 10 Hz), run by ``LocalExecutor`` with one worker and
then with two, each from a fresh folder; the throughput is runs per wall-clock minute, the
whole sweep timed (process start-up, imports and model build included). With the ``ray``
extra installed, the Ray executor (local cluster, two CPUs) is timed on the same sweep too
(issue 14: within 10 % of local).

    .venv/bin/python benchmarks/bench_sweep.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from orchard_sim.harness.sweep import LocalExecutor, RayExecutor, run_sweep, sweep_from_mapping

RUNS = 10


def sweep_file(folder: Path):
    base = folder / "base.yaml"
    base.write_text(
        "orchard: {n_rows: 4, trees_per_row: 10}\n"
        "route: {alleys: [1]}\n"
        "sim: {max_duration_s: 12.0}\n"
        "realism: {profile: field, gnss: {time_to_first_fix_s: 0.0, rtk_convergence_s: 0.0}}\n"
    )
    spec = {"base": str(base), "grid": {"seed": list(range(RUNS))}, "timeout_s": 600}
    return sweep_from_mapping(spec, folder / "sweep.yaml")


def timed(executor, folder: Path, name: str) -> float:
    sweep = sweep_file(folder)
    t = time.perf_counter()
    outcomes = run_sweep(sweep, folder / name, executor)
    wall = time.perf_counter() - t
    failed = [o.run_id for o in outcomes if o.status != "ok"]
    assert not failed, f"{name}: runs failed: {failed}"
    return wall


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        one = timed(LocalExecutor(1), folder, "one")
        two = timed(LocalExecutor(2), folder, "two")
        ratio = one / two
        print(
            f"sweep of {RUNS} runs: 1 worker {one:.1f} s ({60 * RUNS / one:.1f} runs/min), "
            f"2 workers {two:.1f} s ({60 * RUNS / two:.1f} runs/min): {ratio:.2f}x "
            f"[bar >= 1.8: {'ok' if ratio >= 1.8 else 'MISSED'}]"
        )
        try:
            import ray  # noqa: F401
        except ImportError:
            print("Ray executor: not installed (pip install 'orchard-sim[ray]'), not timed")
            return
        on_ray = timed(RayExecutor(None, 2), folder, "ray")
        slower = on_ray / two - 1.0
        print(
            f"Ray executor, 2 CPUs: {on_ray:.1f} s, {100 * slower:+.1f} % against local "
            f"[bar within 10 %: {'ok' if slower <= 0.10 else 'MISSED'}]"
        )


if __name__ == "__main__":
    main()
