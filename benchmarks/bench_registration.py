"""The ICP study's registration comparison on simulated scans: ICP, SAC-IA alone, SIFT-ICP.

Pairs of C16 scans (porous canopy) in the NDT study's orchard (rows 6 m, trees 3 m), both
levelled, the second registered onto the first from the identity, for two sets of poor
initial guesses:

- ``turn``: the second scan 0.5-2 m on and turned 25-45 degrees (a headland turn);
- ``40 frames``: the study's gap, 40 frames at 10 Hz and 1 m/s: 3-5 m on (more than a tree
  spacing) and turned up to 30 degrees.

ICP stops when a step moves the estimate by less than 0.1 mm and 1e-5 rad, or after 50
iterations; ICP-MSE is the same ICP stopped also when the pairs' mean squared distance
improves by less than 0.1 % (Besl and McKay's rule), which ends a run into a wrong minimum
sooner. ``... to conv.`` rows run ICP (and SIFT-ICP's fine stage) to the step rule alone
(:data:`CONVERGED_CAP` iterations at most, never reached): the study's comparison, whose
ICP runs long from a poor guess, is of methods run to convergence.

Success: within 10 cm and 1 degree of the true motion. Printed per method: success rate,
median iterations (ICP's, after the coarse alignment for SIFT-ICP), median residual of the
successes (RMS pair distance, m) and median time; then the time ratio ICP / SIFT-ICP,
measured in the same run, with each scan's features counted once per registration (a
sequence computes them once a scan) and with both clouds' features counted, capped at 50
iterations and run to convergence (the bar, issue 11: > 1).

Then ``kiss_icp_ins`` and ``sift_icp_ins`` in the closed loop (a small orchard under a dense
canopy, field realism, 45 s), :data:`LOOP_ROUNDS` runs each, interleaved: the time each takes
per LiDAR sweep (p50 / p95, medians over the runs; the bar is 50 ms on one core) and the
runs' real-time factor (median and range; bar: 2x).

    .venv/bin/python benchmarks/bench_registration.py
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from scipy.spatial import cKDTree

from nav_stack.geometry import quat_from_euler, quat_to_matrix
from nav_stack.localization.lidar_ins import LidarInsEkf
from nav_stack.localization.ndt import voxel_downsample
from nav_stack.messages import Extrinsics, LidarScan
from nav_stack.registration.icp import Registration, icp
from nav_stack.registration.sift_icp import features, sac_ia
from orchard_sim.config import CanopyConfig, LidarConfig, OrchardConfig, Scenario
from orchard_sim.harness.run import simulate
from orchard_sim.sensors.lidar import Lidar
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.mesh import static_mesh

CASES = 20
CONVERGED_CAP = 1000
"""Iteration limit of the runs to convergence (the step rule ends them first)."""
SENSOR_HEIGHT_M = 0.7
T = TypeVar("T")


class _StandingPose:
    """A sensor standing at one pose for the whole sweep (what ``Lidar.measure`` reads)."""

    def __init__(self, position_m: np.ndarray, yaw_rad: float) -> None:
        self.position_m = position_m
        self.rotation = quat_to_matrix(quat_from_euler(0.0, 0.0, yaw_rad))
        self.stamp_s = 0.1

    def site_poses(self, site: str, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(np.atleast_1d(times_s))
        return np.tile(self.position_m, (n, 1)), np.tile(self.rotation, (n, 1, 1))


def _cloud(scan: LidarScan) -> np.ndarray:
    """Points above the ground (its rings move with the sensor), thinned to 0.1 m."""
    points = scan.points_m
    return voxel_downsample(points[points[:, 2] > 0.3 - SENSOR_HEIGHT_M], 0.1)


def _scan(lidar: Lidar, position_m: np.ndarray, yaw_rad: float, seed: int) -> np.ndarray:
    pose = _StandingPose(position_m, yaw_rad)
    return _cloud(lidar.measure(pose, np.random.default_rng(seed)))  # type: ignore[arg-type]


def _pairs(lidar: Lidar, kind: str, rng: np.random.Generator) -> list[tuple]:
    out = []
    for case in range(CASES):
        alley_y = 3.0 + 6.0 * rng.integers(0, 4)
        start = np.array([rng.uniform(8.0, 28.0), alley_y + rng.normal(0, 0.2), SENSOR_HEIGHT_M])
        if kind == "turn":
            step = rng.uniform(0.5, 2.0)
            turn = rng.choice([-1.0, 1.0]) * np.radians(rng.uniform(25.0, 45.0))
        else:
            step = rng.uniform(3.0, 5.0)
            turn = np.radians(rng.uniform(-30.0, 30.0))
        offset = np.array([step, rng.normal(0.0, 0.2), 0.0])
        first = _scan(lidar, start, 0.0, case)
        second = _scan(lidar, start + offset, turn, case + 99)
        out.append((first, second, offset, turn))
    return out


def _errors(rotation: np.ndarray, translation: np.ndarray, offset, turn) -> tuple[float, float]:
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    yaw_error = abs((yaw - turn + np.pi) % (2.0 * np.pi) - np.pi)
    return float(np.linalg.norm(translation[:2] - offset[:2])), float(np.degrees(yaw_error))


def _timed(call: Callable[..., T], *args: Any, **kwargs: Any) -> tuple[T, float]:
    """``call(*args, **kwargs)`` and the seconds it took."""
    t0 = time.perf_counter()
    out = call(*args, **kwargs)
    return out, time.perf_counter() - t0


def _row(name: str, registration: Registration, seconds: float) -> tuple:
    """A table row: name, motion, iterations, residual and time."""
    motion = (registration.rotation, registration.translation_m)
    return name, motion, registration.iterations, registration.residual_m, seconds


def main() -> None:
    layout = generate_layout(
        OrchardConfig.model_validate({"n_rows": 5, "trees_per_row": 14}), np.random.default_rng(7)
    )
    lidar = Lidar(
        LidarConfig(preset="c16"),
        CanopyConfig(porosity=0.3),
        SceneRaycaster(static_mesh(layout)),
        Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])),
    )
    print("method         guesses    success  iterations  residual_m  time_s")
    for kind in ("turn", "40 frames"):
        rows: dict[str, list[tuple[bool, int, float, float]]] = {
            name: []
            for name in ("ICP", "ICP-MSE", "SAC-IA", "SIFT-ICP", "ICP to conv.", "SIFT to conv.")
        }
        feature_s: list[float] = []
        for case, (target, source, offset, turn) in enumerate(
            _pairs(lidar, kind, np.random.default_rng(1))
        ):
            tree = cKDTree(target)
            common = {"target_tree": tree, "levelled": True}
            plain, t_icp = _timed(icp, source, target, max_correspondence_m=1.0, **common)
            quick, t_quick = _timed(
                icp, source, target, max_correspondence_m=1.0, relative_mse_tolerance=1e-3, **common
            )
            long, t_long = _timed(
                icp,
                source,
                target,
                max_iterations=CONVERGED_CAP,
                max_correspondence_m=1.0,
                **common,
            )
            source_features, t_features = _timed(features, source)
            target_features = features(target)
            feature_s.append(t_features)
            coarse, t_sac = _timed(
                sac_ia,
                source_features,
                target_features,
                np.random.default_rng(case),
                source,
                tree,
                levelled=True,
            )
            assert coarse is not None
            guess = (coarse.rotation, coarse.translation_m)
            fine, t_fine = _timed(icp, source, target, *guess, max_correspondence_m=0.5, **common)
            fine_long, t_fine_long = _timed(
                icp,
                source,
                target,
                *guess,
                max_iterations=CONVERGED_CAP,
                max_correspondence_m=0.5,
                **common,
            )
            coarse_s = t_features + t_sac
            for name, (rotation, translation), iterations, residual, seconds in (
                _row("ICP", plain, t_icp),
                _row("ICP-MSE", quick, t_quick),
                ("SAC-IA", guess, 0, np.nan, coarse_s),
                _row("SIFT-ICP", fine, coarse_s + t_fine),
                _row("ICP to conv.", long, t_long),
                _row("SIFT to conv.", fine_long, coarse_s + t_fine_long),
            ):
                offset_m, yaw_deg = _errors(rotation, translation, offset, turn)
                ok = offset_m < 0.1 and yaw_deg < 1.0
                rows[name].append((ok, iterations, residual, seconds))
        for name, results in rows.items():
            ok = np.array([r[0] for r in results])
            residual = [r[2] for r in results if r[0]]
            print(
                f"{name:<13}  {kind:<9}  {ok.sum():3d}/{len(ok):<3d}  "
                f"{np.median([r[1] for r in results]):10.0f}  "
                f"{(np.median(residual) if residual else np.nan):10.3f}  "
                f"{np.median([r[3] for r in results]):6.3f}"
            )
        icp_s = np.median([r[3] for r in rows["ICP"]])
        sift_s = np.median([r[3] for r in rows["SIFT-ICP"]])
        both_s = sift_s + np.median(feature_s)
        quick_s = np.median([r[3] for r in rows["ICP-MSE"]])
        converged = np.median([r[3] for r in rows["ICP to conv."]]) / np.median(
            [r[3] for r in rows["SIFT to conv."]]
        )
        print(
            f"  {kind}: ICP / SIFT-ICP time {icp_s / sift_s:.2f} (one scan's features a "
            f"registration), {icp_s / both_s:.2f} (both scans'); ICP-MSE / SIFT-ICP "
            f"{quick_s / sift_s:.2f}; both to convergence {converged:.2f} "
            f"[bar > 1: {'ok' if converged > 1 else 'MISSED'}]"
        )


def sweep_update_ms(localizer: str) -> tuple[np.ndarray, float]:
    """Milliseconds the localizer spends on each LiDAR sweep in a closed-loop run, and RTF."""
    spent: list[float] = []
    original = LidarInsEkf._on_scan

    def timed(self: LidarInsEkf, scan: LidarScan) -> None:
        start = time.perf_counter()
        original(self, scan)
        spent.append(1e3 * (time.perf_counter() - start))

    scenario = Scenario.model_validate(
        {
            "orchard": {
                "n_rows": 3,
                "trees_per_row": 8,
                "canopy": {"clusters_per_m": 5.0, "cluster_radius_m": 0.4, "porosity": 0.15},
            },
            "route": {"alleys": [0]},
            "nav": {"localizer": localizer},
            "sim": {"max_duration_s": 45.0},
            "realism": {
                "profile": "field",
                "gnss": {"time_to_first_fix_s": 0.0, "rtk_convergence_s": 0.0},
            },
        }
    )
    LidarInsEkf._on_scan = timed  # type: ignore[method-assign]
    try:
        result = simulate(scenario)
    finally:
        LidarInsEkf._on_scan = original  # type: ignore[method-assign]
    return np.array(spent), result.metrics["rtf"].value


LOOP_ROUNDS = 3
"""Closed-loop runs of each localizer, interleaved; the verdicts are on the medians (machine
otherwise idle, 2026-12-25 11:54, two calls of three runs each: ``kiss_icp_ins`` with 10
points a KISS-ICP voxel p95 42.7 / 46.8 ms, 1.94-2.07x / 1.76-1.94x; ``sift_icp_ins`` p95
30.2 / 29.8 ms, 2.05-2.60x / 1.90-2.40x)."""


def closed_loop() -> None:
    runs: dict[str, list[tuple[np.ndarray, float]]] = {"kiss_icp_ins": [], "sift_icp_ins": []}
    for _ in range(LOOP_ROUNDS):
        for localizer, done in runs.items():
            done.append(sweep_update_ms(localizer))
    for localizer, done in runs.items():
        p50, p95 = np.median([np.percentile(spent, [50, 95]) for spent, _ in done], axis=0)
        rtfs = [rtf for _, rtf in done]
        rtf = float(np.median(rtfs))
        print(
            f"{localizer}: per sweep p50 {p50:5.1f} ms, p95 {p95:5.1f} ms "
            f"[bar < 50: {'ok' if p95 < 50 else 'MISSED'}]; closed loop RTF {rtf:4.2f} "
            f"[bar >= 2: {'ok' if rtf >= 2 else 'MISSED'}] (medians of {LOOP_ROUNDS} runs; "
            f"RTF {min(rtfs):.2f}-{max(rtfs):.2f})"
        )


if __name__ == "__main__":
    main()
    closed_loop()
