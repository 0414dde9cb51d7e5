"""LiDAR scan time against orchard size (issue 3's bar: <= 15 ms per 28,800-ray scan).

For 100 to 1600 trees, builds the orchard and its ray caster, then times full VLP-16 scans
(porous canopy, range noise, dropout) as the robot would take them: every 0.1 m (1 m/s at
10 Hz) along 6 m of an alley, at four places along it. One core; run it alone.

    .venv/bin/python benchmarks/bench_lidar.py
"""

from __future__ import annotations

import time

import numpy as np

from nav_stack.messages import Extrinsics
from orchard_sim.config import CanopyConfig, LidarConfig, OrchardConfig
from orchard_sim.sensors.lidar import Lidar
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.mesh import static_mesh

PLACES = 4
SCANS_PER_PLACE = 60


def main() -> None:
    print(
        f"{'trees':>6} {'faces':>10} {'bvh build s':>12} {'scan ms (median)':>17} "
        f"{'p90':>6} {'rays cast':>10} {'returns':>8}"
    )
    for trees in (100, 200, 400, 800, 1600):
        cfg = OrchardConfig(n_rows=10, trees_per_row=trees // 10)
        layout = generate_layout(cfg, np.random.default_rng(0))
        mesh = static_mesh(layout)
        t0 = time.perf_counter()
        caster = SceneRaycaster(mesh)
        build = time.perf_counter() - t0
        lidar = Lidar(
            LidarConfig(), CanopyConfig(), caster, Extrinsics(np.zeros(3), np.array([1.0, 0, 0, 0]))
        )
        lane = layout.lanes[4].points_xy_m
        rng = np.random.default_rng(1)
        times, returns = [], []
        for i in range(PLACES * SCANS_PER_PLACE):
            place, step = divmod(i, SCANS_PER_PLACE)
            xy = lane[int(len(lane) * (place + 0.5) / PLACES)] + [0.1 * step - 3.0, 0.0]
            origin = np.array([[xy[0], xy[1], 0.49]])
            origins = np.repeat(origin, lidar.rays_per_group * lidar.n_groups, axis=0)
            t = time.perf_counter()
            hits = caster.cast(origins, lidar.directions, 100.0, 0.35, rng)
            r = hits.distance_m + 0.03 * rng.standard_normal(len(hits.distance_m))
            keep = hits.hit & (r > 0.3) & (rng.random(len(r)) > 0.02)
            _ = lidar.directions[keep] * r[keep, None]
            times.append(time.perf_counter() - t)
            returns.append(int(keep.sum()))
        ms = np.array(times) * 1000
        print(
            f"{layout.n_trees:>6} {len(mesh.mesh.faces):>10} {build:>12.2f} "
            f"{np.median(ms):>17.1f} {np.percentile(ms, 90):>6.1f} {len(lidar.directions):>10} "
            f"{int(np.mean(returns)):>8}"
        )


if __name__ == "__main__":
    main()
