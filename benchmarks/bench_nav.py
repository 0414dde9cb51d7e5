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
from orchard_sim.harness.run import simulate
from orchard_sim.seeding import world_rng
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
    layout = make_layout(big.orchard, world_rng(0))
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


def bench_ndt() -> None:
    """NDT: mapping the demo orchard, then the cost of one scan match on its trellis map."""
    from nav_stack.localization.deskew import scan_in_body
    from nav_stack.localization.ndt import NdtMap, NdtMatcher, voxel_downsample
    from nav_stack.mapping.pcd import read_pcd
    from orchard_sim.harness.prior_map import cached_map

    scenario = load_scenario("scenarios/demo.yaml")
    t = time.perf_counter()
    path, built = cached_map(scenario)
    print(f"demo trellis map: {'built' if built else 'cached'} in {time.perf_counter() - t:.1f} s")
    matcher = NdtMatcher(NdtMap.from_points(read_pcd(path), 1.0))
    result = simulate(
        scenario.model_copy(
            update={"sim": scenario.sim.model_copy(update={"max_duration_s": 20.0})}
        )
    )
    truth = result.truth
    times, iterations = [], []
    for scan in result.sensor_log.readings["lidar"][20::10]:
        end = scan.stamp_s + scan.sweep_duration_s
        k = min(int(np.searchsorted(truth.time_s, end)), len(truth) - 1)
        from nav_stack.geometry import quat_to_matrix

        r = quat_to_matrix(truth.quat_wxyz[k])
        points = voxel_downsample(scan_in_body(scan), 0.6)
        t = time.perf_counter()
        out = matcher.align(points, r, truth.position_m[k] + np.array([0.1, -0.1, 0.0]))
        times.append(time.perf_counter() - t)
        iterations.append(out.iterations)
    print(
        f"NDT match from 14 cm off ({len(points)} points, 1 m voxels): median "
        f"{np.median(times) * 1e3:.0f} ms, {np.median(iterations):.0f} iterations"
    )


if __name__ == "__main__":
    main()
    bench_ndt()
