"""KISS-ICP's cost and accuracy by its convergence criterion, on the sweeps of a real drive.

What ``nav_stack.localization.lidar_ins.KISS_CONVERGENCE`` trades (its docstring has the
figures, and why KISS-ICP's default stays in the INS filters while the LIO-SAM family uses
5e-3, ``lio_sam.LIO_SAM_KISS_CONVERGENCE``). It drives
the tag study's orchard as ``bench_graph.py`` does (``april_lio_sam``, 1 m/s, alleys 0, 1, 0,
field realism), records every sweep the localizer's KISS-ICP registers with the INS's
predicted motion, and registers the same sweeps again, on one core, with each criterion:
the time a sweep (preprocessing, deskewing, registration, map update), the error of the
registered motion over 5 s windows against the truth (RMS of the translation and of the
rotation angle, windows every second), and the error at the end of the drive with the
start aligned. Run it alone.

    .venv/bin/python benchmarks/bench_kiss.py
"""

from __future__ import annotations

import time

import numpy as np
from bench_graph import drive
from scipy.spatial.transform import Rotation

from nav_stack.localization import lidar_ins
from nav_stack.messages import LidarScan
from orchard_sim.sim.truth import GroundTruth

CRITERIA = (1e-4, 1e-3, 2e-3, 5e-3, 1e-2)
"""KISS-ICP's default first, then coarser."""

WINDOW_SWEEPS = 50
"""5 s at 10 Hz."""


def record() -> tuple[list[tuple[LidarScan, np.ndarray]], GroundTruth, tuple[float, float, float]]:
    """The sweeps (and predicted motions) the drive's KISS-ICP registered, the truth, and the
    localizer's voxel, maximum and minimum range."""
    sweeps: list[tuple[LidarScan, np.ndarray]] = []
    register = lidar_ins.KissOdometry.register

    def recording(
        self: lidar_ins.KissOdometry, scan: LidarScan, predicted_motion: np.ndarray
    ) -> np.ndarray | None:
        sweeps.append((scan, np.array(predicted_motion)))
        return register(self, scan, predicted_motion)

    lidar_ins.KissOdometry.register = recording  # type: ignore[method-assign]
    try:
        result = drive(10.0)
    finally:
        lidar_ins.KissOdometry.register = register  # type: ignore[method-assign]
    graph = result.nav.localizer
    return sweeps, result.truth, (graph.voxel_m, graph.max_range_m, graph.min_range_m)


def truth_poses(truth: GroundTruth, times_s: np.ndarray) -> np.ndarray:
    """(N, 4, 4) base_link in the world at the truth samples nearest ``times_s``."""
    i = np.clip(np.searchsorted(truth.time_s, times_s), 1, len(truth.time_s) - 1)
    nearest = np.where(
        np.abs(truth.time_s[i] - times_s) < np.abs(truth.time_s[i - 1] - times_s), i, i - 1
    )
    poses = np.tile(np.eye(4), (len(times_s), 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(truth.quat_wxyz[nearest][:, [1, 2, 3, 0]]).as_matrix()
    poses[:, :3, 3] = truth.position_m[nearest]
    return poses


def errors(poses: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """RMS 5 s motion error (m, deg) and the end's position error (m), start aligned."""
    translation, angle = [], []
    for k in range(0, len(poses) - WINDOW_SWEEPS, 10):
        moved = np.linalg.inv(poses[k]) @ poses[k + WINDOW_SWEEPS]
        true = np.linalg.inv(truth[k]) @ truth[k + WINDOW_SWEEPS]
        error = np.linalg.inv(true) @ moved
        translation.append(np.linalg.norm(error[:3, 3]))
        angle.append(np.degrees(np.linalg.norm(Rotation.from_matrix(error[:3, :3]).as_rotvec())))
    end = np.linalg.norm((truth[0] @ poses[-1])[:3, 3] - truth[-1][:3, 3])
    return (
        float(np.sqrt(np.mean(np.square(translation)))),
        float(np.sqrt(np.mean(np.square(angle)))),
        float(end),
    )


def main() -> None:
    sweeps, truth, ranges = record()
    ends_s = np.array([s.stamp_s + float(np.max(s.time_offset_s)) for s, _ in sweeps])
    true_poses = truth_poses(truth, ends_s)
    print(f"{len(sweeps)} sweeps of the tag study's drive, each registered again on one core")
    print(f"{'criterion':>10} {'ms/sweep':>9} {'5 s error cm':>13} {'deg':>6} {'end m':>6}")
    for criterion in CRITERIA:
        odometry = lidar_ins.KissOdometry(*ranges, convergence=criterion)
        poses, spent_s = [], 0.0
        for scan, predicted in sweeps:
            tic = time.perf_counter()
            odometry.register(scan, predicted)
            spent_s += time.perf_counter() - tic
            assert odometry.pose is not None
            poses.append(odometry.pose)
        cm, deg, end_m = errors(np.array(poses), true_poses)
        mark = "  (KISS_CONVERGENCE)" if criterion == lidar_ins.KISS_CONVERGENCE else ""
        print(
            f"{criterion:>10g} {1000 * spent_s / len(sweeps):>9.1f} {100 * cm:>13.1f} "
            f"{deg:>6.3f} {end_m:>6.2f}{mark}"
        )


if __name__ == "__main__":
    main()
