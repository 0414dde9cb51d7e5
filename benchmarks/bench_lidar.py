"""LiDAR scan time against orchard size, the way the robot takes scans (issue 14's bar: <= 10 ms).

For 100 to 1600 trees (and the 4,000- and 11,000-tree blocks with ``--large``), builds the
orchard, its ray caster and the robot's sensor suite from a scenario, then times
``Lidar.measure_labelled`` — the whole sensor: motion-distorted rays from the interpolated
poses of a robot driving an alley at 1 m/s with a slow yaw, porous canopy, noise, dropout, a
``LidarScan`` and its labels out — under the ``ideal`` and the ``field`` realism profiles
(field adds per-laser calibration errors, mixed pixels at edges, wire footprints, grass,
the power budget and the coherent, swaying canopy). 60 scans at each of four places along
the middle alley (in the middle of a block every direction has canopy). Each size and
profile is measured with Embree tracing on one thread and on two (the scans are the same to
the bit; ``--threads`` picks other counts).

    .venv/bin/python benchmarks/bench_lidar.py [--large] [--threads 1,2]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from orchard_sim.config import Scenario
from orchard_sim.sensors.lidar import Lidar
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.sensors.suite import SensorSuite
from orchard_sim.world.build import build_model
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.mesh import static_mesh

PLACES = 4
SCANS_PER_PLACE = 60
SPEED_MPS = 1.0
YAW_RATE_RADPS = 0.05
STEP_S = 0.002


def scan_times_ms(
    trees: int, profile: str, threads: int | None = None
) -> tuple[np.ndarray, int, int, float]:
    """Times (ms) of every scan, mean returns, mesh faces and the BVH build time (s)."""
    rows = 10 if trees <= 1600 else 60
    scenario = Scenario.model_validate(
        {
            "orchard": {
                "n_rows": rows,
                "trees_per_row": trees // rows,
                # tag36h11 has 587 ids, two tags a bracket every 5 m: too few past 490 trees.
                "tags": {"enabled": trees <= 400},
            },
            "realism": {"profile": profile},
            "sensors": {"camera": {"enabled": False}},
        }
    )
    layout = generate_layout(scenario.orchard, np.random.default_rng(0))
    mesh = static_mesh(layout)
    t0 = time.perf_counter()
    caster = SceneRaycaster(mesh, threads=threads)
    build_s = time.perf_counter() - t0
    lane = layout.lanes[len(layout.lanes) // 2].points_xy_m  # the middle alley (4 of 9 at 10 rows)
    model = build_model(layout, scenario.robot, (*lane[0], 0.0))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    suite = SensorSuite(scenario, model, data, layout, caster)
    lidar = next(s for s in suite.sensors if isinstance(s, Lidar))
    context = suite.context
    rng = np.random.default_rng(1)
    times, returns = [], []
    for place in range(PLACES):
        start = lane[int(len(lane) * (place + 0.5) / PLACES)] - [3.0, 0.0]
        context.reset(0.0)
        lidar.reset(rng)
        stamp = 0.0
        for _ in range(SCANS_PER_PLACE):
            for _ in range(round(lidar.sweep_s / STEP_S)):
                stamp += STEP_S
                yaw = YAW_RATE_RADPS * stamp
                position = [start[0] + SPEED_MPS * stamp, start[1], 0.0]
                context.poses.push(stamp, position, [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
            context.stamp_s = stamp
            t = time.perf_counter()
            scan, _labels = lidar.measure_labelled(context, rng)
            times.append(time.perf_counter() - t)
            returns.append(len(scan.range_m))
    suite.close()
    caster.close()
    return np.array(times) * 1000.0, int(np.mean(returns)), len(mesh.mesh.faces), build_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--large", action="store_true", help="also 4,000 and 11,000 trees")
    parser.add_argument("--threads", default="1,2", help="thread counts, comma-separated")
    args = parser.parse_args()
    sizes = [100, 400, 1600] + ([4000, 10800] if args.large else [])
    thread_counts = [int(t) for t in args.threads.split(",")]
    print(
        f"{'trees':>6} {'faces':>10} {'bvh s':>6} {'profile':>8} {'threads':>7} "
        f"{'scan ms p50':>12} {'p90':>6} {'returns':>8}"
    )
    for trees in sizes:
        for profile in ("ideal", "field"):
            for threads in thread_counts:
                ms, returns, faces, build_s = scan_times_ms(trees, profile, threads)
                bar = "ok" if np.median(ms) <= 10.0 else "MISSED"
                print(
                    f"{trees:>6} {faces:>10} {build_s:>6.2f} {profile:>8} {threads:>7} "
                    f"{np.median(ms):>12.1f} {np.percentile(ms, 90):>6.1f} {returns:>8}  "
                    f"[bar <= 10 ms: {bar}]"
                )


if __name__ == "__main__":
    main()
