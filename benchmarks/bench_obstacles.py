"""Obstacles: what they cost the LiDAR, and what detection and local planning cost per scan.

Issue 12's bars: moving obstacles cost at most 10 % of a LiDAR scan; detection + local
planning under 10 ms per scan on one core.

1. LiDAR: the robot stands in alley 0 of the gates' obstacle course (field realism) with a
   person and a vehicle walking/driving in front of it; each scan ``Lidar.measure`` is timed
   twice in a row, once with the movers cast and once with the ray caster told there are
   none (the static cast, the same work either way, comes first; the movers are merged
   after it). Ratio of the medians. (Comparing with a world without movers would not do: the
   movers hide part of the porous canopy behind them, so the static cast gets cheaper.)
2. Perception + local planning: the gates' obstacle course (``scenarios/ci/base/
   obstacle_course.yaml``) driven closed loop; the wall time of every ``plan`` call that took
   a scan (detection, tracking, the detour/stop decision) is collected. OpenCV and BLAS are
   not involved; NumPy/SciPy run on the calling thread (one core).

    .venv/bin/python benchmarks/bench_obstacles.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from nav_stack.planning import local as local_planning
from orchard_sim.config import load_scenario, scenario_from_dict
from orchard_sim.harness.closed_loop import drive_closed_loop
from orchard_sim.harness.session import Session, start_pose
from orchard_sim.robot.drive import Twist
from orchard_sim.seeding import world_rng
from orchard_sim.world import make_layout

COURSE = Path(__file__).resolve().parent.parent / "scenarios/ci/base/obstacle_course.yaml"
MOVERS = [
    {
        "kind": "person",
        "alley": 0,
        "along_m": 6.0,
        "offset_m": -2.5,
        "path": [{"along_m": 6.0, "offset_m": 2.5}],
        "speed_mps": 0.5,
    },
    {
        "kind": "vehicle",
        "alley": 0,
        "along_m": 14.0,
        "offset_m": 1.0,
        "path": [{"along_m": 4.0, "offset_m": 1.0}],
        "speed_mps": 0.8,
    },
]


def lidar_scan_ms(scans: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Times (ms) of ``scans`` LiDAR scans of a standing robot: movers cast, and not."""
    base = load_scenario(COURSE).model_dump(mode="json")
    base["obstacles"] = MOVERS
    scenario = scenario_from_dict(base)
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))
    session = Session(scenario, layout, start_pose(layout, scenario))
    lidar = next(s for s in session.suite.sensors if s.name == "lidar")
    caster = lidar.raycaster  # type: ignore[attr-defined]
    course = caster.moving
    rng = np.random.default_rng(0)
    with_movers, without = [], []
    try:
        for _ in range(scans):
            session.step(Twist(0.0, 0.0))
            context = session.suite.context
            context.stamp_s = session.sim.clock.time_s
            for out, moving in ((with_movers, course), (without, None)):
                caster.moving = moving
                tic = time.perf_counter()
                lidar.measure(context, rng)
                out.append(time.perf_counter() - tic)
    finally:
        caster.moving = course
        session.close()
    return 1e3 * np.array(with_movers), 1e3 * np.array(without)


def planning_ms() -> tuple[np.ndarray, dict[str, float]]:
    """Wall times (ms) of the local planner's steps that took a scan, and the run's metrics."""
    times: list[float] = []
    original = local_planning.ObstacleAvoidance.plan

    def timed(self: local_planning.ObstacleAvoidance, estimate, stamp_s):  # type: ignore[no-untyped-def]
        had_scan = bool(self._scans)
        tic = time.perf_counter()
        plan = original(self, estimate, stamp_s)
        if had_scan:
            times.append(time.perf_counter() - tic)
        return plan

    local_planning.ObstacleAvoidance.plan = timed  # type: ignore[method-assign]
    try:
        result = drive_closed_loop(load_scenario(COURSE))
    finally:
        local_planning.ObstacleAvoidance.plan = original  # type: ignore[method-assign]
    metrics = {k: m.value for k, m in result.metrics.items()}
    return 1e3 * np.array(times), metrics


def main() -> None:
    """Print both measurements."""
    with_movers, without = lidar_scan_ms()
    a, b = float(np.median(without)), float(np.median(with_movers))
    print("LiDAR scan, standing robot, field realism (60 scans, each timed both ways):")
    print(f"  movers not cast p50 {a:6.2f} ms")
    print(f"  2 movers cast   p50 {b:6.2f} ms   (+{100.0 * (b / a - 1.0):.1f} %; bar: <= 10 %)")
    times, metrics = planning_ms()
    p50, p95, worst = np.percentile(times, [50, 95, 100])
    print(f"Detection + tracking + local planning per scan ({len(times)} scans, gates' course):")
    print(f"  p50 {p50:.2f} ms  p95 {p95:.2f} ms  max {worst:.2f} ms   (bar: < 10 ms)")
    print(
        f"  run: collisions {metrics['collisions']:.0f}, stops {metrics['stops']:.0f}, "
        f"min clearance to obstacles {metrics['min_clearance_obstacles']:.2f} m, "
        f"duration {metrics['duration_s']:.1f} s"
    )


if __name__ == "__main__":
    main()
