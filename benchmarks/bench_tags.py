"""AprilTag detection time and corner accuracy on 1280x720 camera frames.

Renders frames from the left camera (``sensors.camera.mount: left``) every 0.5 m down alley 0
of a small orchard, ideal and field camera (lens distortion, noise, auto exposure), and times
``AprilTagDetector.detect`` on each (issue 13's bar: < 20 ms on one core): the whole-frame
sub-pixel search, the corners placed on a crop around each tag, and the poses. Both corner
refinements on the same frames: ``reference`` (the AprilTag library's corners where it reads
the tag, the default) and ``opencv`` (OpenCV's AprilTag refinement alone); for each, the
distance of every detected corner from where the tag's true corner projects through the
camera's true lens (the detector's own error, not the calibration's; issue 16), and
the share of tags whose corners came from the library. Then, over both profiles, the
corners' error by the method that placed them (``corner_method``): the RMS per axis is what
:meth:`AprilTagDetector.corner_sd_px` should say. Run it alone.

    .venv/bin/python benchmarks/bench_tags.py
"""

from __future__ import annotations

import time

import cv2
import mujoco
import numpy as np

from nav_stack.perception.apriltag import AprilTagDetector
from orchard_sim.config import Scenario
from orchard_sim.sensors.base import SensorContext
from orchard_sim.sensors.camera import Camera, true_tag_corners_px
from orchard_sim.world.build import build_model
from orchard_sim.world.layout import generate_layout

FRAMES = 40


def main() -> None:
    cv2.setNumThreads(1)  # the bar's one core (OpenCV's ArUco search runs its passes in parallel)
    by_method: dict[str, list[np.ndarray]] = {}
    print(
        f"{'camera':>7} {'corners':>10} {'frames':>7} {'tags/frame':>11} {'detect ms p50':>14} "
        f"{'p90':>6} {'corner px p50':>14} {'p90':>6} {'max':>6} {'library':>8}"
    )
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
        detectors = {
            name: AprilTagDetector(layout.tags.size_m, corner_refinement=name)
            for name in ("reference", "opencv")
        }
        rng = np.random.default_rng(0)
        times: dict[str, list[float]] = {name: [] for name in detectors}
        errors_px: dict[str, list[float]] = {name: [] for name in detectors}
        library: dict[str, list[bool]] = {name: [] for name in detectors}
        tags = []
        try:
            for i in range(FRAMES):
                data.qpos[0] = 2.0 + 0.5 * i
                mujoco.mj_forward(model, data)
                context.reset(0.0)
                frame = camera.measure(context, rng)
                if frame is None:
                    continue
                for name, detector in detectors.items():
                    t = time.perf_counter()
                    detections = detector.detect(frame)
                    times[name].append(time.perf_counter() - t)
                    for d in detections:
                        index = int(np.flatnonzero(layout.tags.tag_id == d.tag_id)[0])
                        truth = true_tag_corners_px(
                            layout, index, data, camera.camera_id, camera.true_intrinsics
                        )
                        errors_px[name] += np.linalg.norm(d.corners_px - truth, axis=1).tolist()
                        library[name].append(d.corner_method == "reference")
                        by_method.setdefault(d.corner_method, []).append(d.corners_px - truth)
                tags.append(len(detections))
        finally:
            camera.close()
        for name in detectors:
            ms = 1000.0 * np.array(times[name])
            e = np.array(errors_px[name])
            bar = "ok" if np.median(ms) < 20.0 else "MISSED"
            print(
                f"{profile:>7} {name:>10} {len(ms):>7} {np.mean(tags):>11.2f} "
                f"{np.median(ms):>14.1f} {np.percentile(ms, 90):>6.1f} {np.median(e):>14.2f} "
                f"{np.percentile(e, 90):>6.2f} {e.max():>6.2f} {np.mean(library[name]):>8.0%}"
                f"  [bar < 20 ms: {bar}]"
            )
    header = f"{'corner method':>16} {'corners':>8} {'RMS per axis px':>16} {'p90 px':>7}"
    print(f"\n{header} {'max':>6}")
    for method, offsets in sorted(by_method.items()):
        d = np.concatenate(offsets)
        e = np.linalg.norm(d, axis=1)
        print(
            f"{method:>16} {len(d):>8} {np.sqrt(np.mean(d**2)):>16.2f} "
            f"{np.percentile(e, 90):>7.2f} {e.max():>6.2f}"
        )


if __name__ == "__main__":
    main()
