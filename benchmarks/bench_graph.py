"""April-LIO-SAM in the closed loop: iSAM2 update per keyframe, tag detection per frame, loop
closures, and the run's real-time factor with the camera at 10 Hz (issue 13's bars: one
iSAM2 update per keyframe < 30 ms, detection < 20 ms, RTF >= 1, aim 2).

The tag study's orchard (``scenarios/papers/april_lio_sam/orchard.yaml``: 3 x 12 trees, tags
every 5 m at 0.8 m, the left camera, field realism, no GNSS after the start) at 1 m/s, down
alley 0 and up alley 1 and down alley 0 again (a row driven again: loop closures), the camera
at 10 Hz (and the RTF again at the study's 5 Hz). Times are the localizer's own
(``LioSam.timings_s``; detection on the detector's thread, while the loop goes on); the RTF
is the whole loop's (simulation, sensors, rendering and the nav stack, on both cores: the
camera renders and develops its frames, and the detector runs, on threads of their own).
Run it alone.

    .venv/bin/python benchmarks/bench_graph.py
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from nav_stack.messages import CameraFrame, TagMap
from nav_stack.perception.apriltag import AprilTagDetector
from orchard_sim.harness.overrides import load_with_overrides
from orchard_sim.harness.run import RunResult, simulate

SCENARIO = Path(__file__).parent.parent / "scenarios/papers/april_lio_sam/orchard.yaml"


class FrameKeeper:
    """Keeps every 10th camera frame of a run (for timing the detector alone afterwards)."""

    def __init__(self) -> None:
        self.frames: list[CameraFrame] = []
        self._seen = 0

    def update(self, message: object) -> None:
        if isinstance(message, CameraFrame):
            if self._seen % 10 == 0:
                self.frames.append(message)
            self._seen += 1


def detection_alone_ms(frames: list[CameraFrame], tags: TagMap) -> np.ndarray:
    """The detector's time per frame on one core, the run over (the bar's; in the loop it has
    a thread of its own and shares the cores with the simulation).

    The frames are detected twice and the second pass is timed: right after the run the first
    pass took 1.5x as long (22.8 against 15.4 ms median on the same 38 frames, then 15.5 again;
    16.5 in a fresh process): the first pass after the run is not the detector's steady cost.
    """
    detector = AprilTagDetector(tags.size_m, tags.family)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    out = []
    try:
        for timed in (False, True):
            for frame in frames:
                tic = time.perf_counter()
                detector.detect(frame)
                if timed:
                    out.append(1000.0 * (time.perf_counter() - tic))
    finally:
        cv2.setNumThreads(threads)
    return np.array(out)


def drive(camera_rate_hz: float, keeper: FrameKeeper | None = None) -> RunResult:
    """The benchmark's drive with the camera at ``camera_rate_hz``."""
    scenario = load_with_overrides(
        SCENARIO,
        seed=0,
        overrides={
            "robot.speed_mps": 1.0,
            "route.alleys": [0, 1, 0],
            "sensors.camera.rate_hz": camera_rate_hz,
        },
    )
    return simulate(scenario, observers=[lambda nav: keeper] if keeper else ())


def main() -> None:
    keeper = FrameKeeper()
    result = drive(10.0, keeper)
    graph = result.nav.localizer
    print(f"{'step':>14} {'count':>6} {'p50 ms':>7} {'p95 ms':>7} {'max ms':>7}  bar")
    for name, bar_ms in (("keyframe", 30.0), ("tag_detection", None), ("loop_closure", None)):
        ms = 1000.0 * np.array(graph.timings_s[name])
        if not len(ms):
            print(f"{name:>14} {0:>6}")
            continue
        verdict = (
            ""
            if bar_ms is None
            else (f"p95 < {bar_ms:g} ms: {'ok' if np.percentile(ms, 95) < bar_ms else 'MISSED'}")
        )
        print(
            f"{name:>14} {len(ms):>6} {np.median(ms):>7.1f} {np.percentile(ms, 95):>7.1f} "
            f"{ms.max():>7.1f}  {verdict}"
        )
    tag_map = result.nav.context.tag_map
    assert tag_map is not None, "the tag study's orchard has tags"
    alone = detection_alone_ms(keeper.frames, tag_map)
    print(
        f"{'detection alone':>14} {len(alone):>6} {np.median(alone):>7.1f} "
        f"{np.percentile(alone, 95):>7.1f} {alone.max():>7.1f}  p95 < 20 ms: "
        f"{'ok' if np.percentile(alone, 95) < 20.0 else 'MISSED'} (one core, the run over)"
    )
    frames = len(graph.timings_s["tag_detection"]) + graph.frames_not_detected
    print(
        f"{graph.frames_not_detected} of {frames} frames not detected (every tag that could "
        f"be sighted was, that keyframe); {graph.keyframes} keyframes, "
        f"{graph.tag_factors} tag sightings, {graph.loop_closures}/{graph.loop_attempts} loop "
        f"closures, {result.metrics['loc_ate_horizontal_rmse'].value * 100:.1f} cm RMS"
    )
    for rate_hz, run in ((10.0, result), (5.0, drive(5.0))):
        rtf = run.metrics["rtf"].value
        verdict = f"  [bar >= 1: {'ok' if rtf >= 1 else 'MISSED'}]" if rate_hz == 10.0 else ""
        print(f"whole loop, camera {rate_hz:g} Hz: RTF {rtf:.2f}{verdict}")


if __name__ == "__main__":
    main()
