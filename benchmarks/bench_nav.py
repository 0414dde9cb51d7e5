"""Cost of the navigation stack's parts, replayed on a recorded run (demo orchard).

- ``gnss_ins_ekf`` update time per message kind (IMU prediction at 200 Hz, encoder and GNSS
  corrections): a localizer must keep up with its sensors many times over on one core.
- pure pursuit and LQR command time; serpentine planning time on a 10 x 40 orchard's map.

    .venv/bin/python benchmarks/bench_nav.py
"""

from __future__ import annotations

import time
from collections import defaultdict

import numpy as np

from nav_stack import registry
from nav_stack.messages import Mission, PoseEstimate
from orchard_sim.config import Scenario, load_scenario
from orchard_sim.run import simulate
from orchard_sim.seeding import child_generators
from orchard_sim.world import make_layout
from orchard_sim.world.survey import surveyed_vector_map


def main() -> None:
    scenario = load_scenario("scenarios/demo.yaml")
    scenario = scenario.model_copy(
        update={
            "sensors": scenario.sensors.model_copy(
                update={"lidar": scenario.sensors.lidar.model_copy(update={"enabled": False})}
            )
        }
    )
    result = simulate(scenario)
    log = result.sensor_log.readings
    messages = sorted(
        (m for name in ("imu", "gnss", "wheel_odometry") for m in log[name]),
        key=lambda m: m.stamp_s,
    )
    # The recorded robot stood still for about 1 s (the closed loop's own alignment): align on
    # the first half second of it.
    ekf = registry.create("localizer", "gnss_ins_ekf", result.nav.context, {"alignment_s": 0.5})
    times: dict[str, list[float]] = defaultdict(list)
    for message in messages:
        t = time.perf_counter()
        ekf.update(message)
        times[type(message).__name__].append(time.perf_counter() - t)
    assert ekf.aligned and ekf.accepted_fixes > 0, "the replay never aligned"
    sim_s = messages[-1].stamp_s - messages[0].stamp_s
    total = sum(sum(v) for v in times.values())
    for kind, values in sorted(times.items()):
        p50, p95 = np.percentile(values, [50, 95]) * 1e6
        print(
            f"gnss_ins_ekf {kind:>14}: p50 {p50:6.1f} us, p95 {p95:6.1f} us "
            f"({len(values)} messages)"
        )
    print(
        f"gnss_ins_ekf total: {total:.2f} s for {sim_s:.0f} s of data "
        f"({sim_s / total:.0f}x real time)"
    )

    path = result.path
    for name in ("pure_pursuit", "lqr"):
        controller = registry.create("controller", name, result.nav.context)
        controller.reset(path)
        truth = result.truth
        samples = []
        for k in range(0, len(truth), 5):
            est = PoseEstimate(
                truth.time_s[k], truth.position_m[k], truth.quat_wxyz[k], np.zeros((6, 6)), "rtk"
            )
            t = time.perf_counter()
            controller.command(est, est.stamp_s)
            samples.append(time.perf_counter() - t)
        print(f"{name:>12} command: p50 {np.median(samples) * 1e6:6.1f} us")

    big = Scenario.model_validate({"orchard": {"n_rows": 10, "trees_per_row": 40}})
    layout = make_layout(big.orchard, child_generators(0)["world"])
    t = time.perf_counter()
    vmap = surveyed_vector_map(layout, 0.02, np.random.default_rng(0))
    built = time.perf_counter() - t
    planner = registry.create("planner", "serpentine", result.nav.context)
    t = time.perf_counter()
    plan = planner.plan(vmap, (*layout.lanes[0].points_xy_m[0], 0.0), Mission(tuple(range(9))))
    planned = time.perf_counter() - t
    print(
        f"vector map of 10 x 40 orchard: {vmap.n_lanes} lanes built in {built:.2f} s; "
        f"serpentine over 9 alleys ({plan.length_m:.0f} m) planned in {planned:.2f} s"
    )


if __name__ == "__main__":
    main()
