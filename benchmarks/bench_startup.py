"""Start-up: how long the command line takes to refuse a bad file, show help, and import all.

Issue 17 asks that a bad file is refused fast (a one-line typo took 5-8 s of imports before
the file was read). Each command is run ``REPEATS`` times as a fresh interpreter
(``python -m orchard_sim``, as the console script runs) and the median wall time printed:
``--help``; ``run`` on a scenario with an unknown field (refused, exit 2); ``run`` on one
with a bad localizer parameter (the named localizer's module is imported to check it); and
an interpreter that imports the whole simulator and every built-in component, for
comparison; and a whole ``run`` of 0.2 s simulated in a 400-tree field orchard, which is a
sweep run's start-up (interpreter, imports, world and sensor build, writing its folder;
issue 14).

    .venv/bin/python benchmarks/bench_startup.py
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPEATS = 5


def wall_s(args: list[str]) -> float:
    """Median wall time of ``python args`` over REPEATS fresh interpreters."""
    times = []
    for _ in range(REPEATS):
        tic = time.perf_counter()
        subprocess.run([sys.executable, *args], capture_output=True, check=False)
        times.append(time.perf_counter() - tic)
    return statistics.median(times)


def main() -> None:
    work = Path(tempfile.mkdtemp(prefix="bench_startup."))
    typo = work / "typo.yaml"
    typo.write_text("robot:\n  sped: 1.0\n")
    bad_param = work / "param.yaml"
    bad_param.write_text("nav:\n  localizer: lio_sam\n  localizer_params: {warp: 1}\n")
    short = work / "short.yaml"
    short.write_text(
        "orchard: {n_rows: 10, trees_per_row: 40}\nrealism: {profile: field}\n"
        "sim: {max_duration_s: 0.2}\n"
    )
    everything = (
        "import orchard_sim.harness.run, orchard_sim.harness.sweep, orchard_sim.viz.report;"
        "from nav_stack import registry;"
        "[registry.factory(k, n) for k in registry.KINDS for n in registry.names(k)]"
    )
    rows = [
        ("orchard-sim --help", ["-m", "orchard_sim", "--help"]),
        ("run: unknown field (exit 2)", ["-m", "orchard_sim", "run", str(typo), "--out", "o"]),
        (
            "run: bad lio_sam parameter (exit 2)",
            ["-m", "orchard_sim", "run", str(bad_param), "--out", "o"],
        ),
        ("import everything", ["-c", everything]),
        (
            "run: 0.2 s of 400 trees, field (start-up)",
            ["-m", "orchard_sim", "run", str(short), "--out", str(work / "short")],
        ),
    ]
    print(f"start-up, median of {REPEATS} fresh interpreters")
    for label, args in rows:
        print(f"  {label:40s} {wall_s(args):6.2f} s")


if __name__ == "__main__":
    main()
