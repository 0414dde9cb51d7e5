"""Rerun recordings: megabytes per simulated minute, and what recording costs the loop.

Issue 16: a recording of a 10-minute run without the camera should open on a laptop (aim:
under 100 MB). The demo scenario (``scenarios/demo.yaml``, camera off) is run for 30 s and
for 90 s of simulated time with each ``--rerun-lidar`` setting; the growth between the two
is the size per simulated minute (the orchard's mesh, logged once, drops out). The same
90 s run without a recorder gives the loop's real-time factor to compare.

    .venv/bin/python benchmarks/bench_rerun.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from orchard_sim.config import load_scenario
from orchard_sim.harness.run import simulate
from orchard_sim.viz.recorder import RerunRecorder

DEMO = Path(__file__).resolve().parent.parent / "scenarios/demo.yaml"


def recorded(lidar: str | None, seconds: float, folder: Path) -> tuple[float, float]:
    """(MB of the recording, real-time factor) of the demo for ``seconds``; None: no recorder."""
    scenario = load_scenario(DEMO)
    sensors = scenario.sensors.model_copy(
        update={"camera": scenario.sensors.camera.model_copy(update={"enabled": False})}
    )
    scenario = scenario.model_copy(
        update={
            "sensors": sensors,
            "sim": scenario.sim.model_copy(update={"max_duration_s": seconds}),
        }
    )
    path = folder / f"{lidar}-{seconds:g}.rrd"
    recorder = None if lidar is None else RerunRecorder("bench", path=path, lidar=lidar)
    tic = time.perf_counter()
    result = simulate(scenario, recorder)
    wall = time.perf_counter() - tic
    size = path.stat().st_size / 1e6 if lidar is not None else 0.0
    return size, result.metrics["duration_s"].value / wall


def main() -> None:
    """Print MB per simulated minute for each LiDAR setting, and the loop's RTF with each."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        _, rtf_none = recorded(None, 90.0, folder)
        print("Rerun recording of the demo (camera off), growth from 30 s to 90 s simulated:")
        print(f"  no recorder          RTF {rtf_none:4.2f}")
        for lidar in ("off", "1-in-20", "1-in-5", "every"):
            short, _ = recorded(lidar, 30.0, folder)
            long, rtf = recorded(lidar, 90.0, folder)
            per_minute = long - short
            print(
                f"  --rerun-lidar {lidar:8s} {per_minute:6.1f} MB per minute "
                f"({10 * per_minute:5.0f} MB per 10 min; file at 90 s {long:5.1f} MB), "
                f"RTF {rtf:4.2f}"
            )


if __name__ == "__main__":
    main()
