"""AprilTag detection time on 1280x720 camera frames (issue 13's bar: < 20 ms on one core).

Renders frames from the left camera (``sensors.camera.mount: left``) every 0.5 m down alley 0
of a small orchard, ideal and field camera (lens distortion, noise, auto exposure), and times
``AprilTagDetector.detect`` on each: the whole-frame sub-pixel search plus the AprilTag corner
refinement on a crop around each tag, and the poses. Run it alone.

    .venv/bin/python benchmarks/bench_tags.py
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from nav_stack.perception.apriltag import AprilTagDetector
from orchard_sim.config import Scenario
from orchard_sim.sensors.base import SensorContext
from orchard_sim.sensors.camera import Camera
from orchard_sim.world.build import build_model
from orchard_sim.world.layout import generate_layout

FRAMES = 40


def main() -> None:
    print(f"{'camera':>7} {'frames':>7} {'tags/frame':>11} {'detect ms p50':>14} {'p90':>6}")
    for profile in ("ideal", "field"):
        scenario = Scenario.model_validate(
            {
                "orchard": {"n_rows": 3, "trees_per_row": 10},
                "sensors": {"camera": {"enabled": True, "mount": "left"}},
                "realism": {"profile": profile},
            }
        )
        layout = generate_layout(scenario.orchard, np.random.default_rng(0))
        model = build_model(layout, scenario.robot, (2.0, 3.0, 0.0))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        context = SensorContext(model, data, 0.002)
        camera = Camera(
            scenario.sensors.camera, model, data, layout, scenario.realism.active("camera"), 0
        )
        detector = AprilTagDetector(layout.tags.size_m)
        rng = np.random.default_rng(0)
        times, tags = [], []
        try:
            for i in range(FRAMES):
                data.qpos[0] = 2.0 + 0.5 * i
                mujoco.mj_forward(model, data)
                context.reset(0.0)
                frame = camera.measure(context, rng)
                if frame is None:
                    continue
                t = time.perf_counter()
                tags.append(len(detector.detect(frame)))
                times.append(time.perf_counter() - t)
        finally:
            camera.close()
        ms = 1000.0 * np.array(times)
        bar = "ok" if np.median(ms) < 20.0 else "MISSED"
        print(
            f"{profile:>7} {len(ms):>7} {np.mean(tags):>11.2f} {np.median(ms):>14.1f} "
            f"{np.percentile(ms, 90):>6.1f}  [bar < 20 ms: {bar}]"
        )


if __name__ == "__main__":
    main()
