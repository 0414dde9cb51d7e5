"""Fingerprints of what the simulator and the nav stack compute: is a change bit-exact?

Speed work here is held to "the same numbers to the bit" (a closed loop is chaotic: a change
of 1e-14 m in one range became another run and failed a gate, 8b0b1c0). Run this before and
after a change, on the same machine and package versions, and compare the lines:

- ``lidar <profile>``: 20 scans of bench_lidar's drive (400 trees, two threads): points,
  ranges, rings, azimuths, firing times, intensity and labels;
- ``loop <localizer> <profile>``: every metric but the timings of bench_loop's 20 s run;
- ``map``: every NDT map the mapper registered to on bench_loop's mapping drive, its poses
  and scores, and the georeferenced cloud it would write.

A fingerprint is only comparable on one machine: Embree's kernels depend on the CPU (an
AVX2-only host rounds some hits one float32 step from an AVX-512 one), and the loops on the
libraries' versions (``constraints.txt``).

    .venv/bin/python benchmarks/fingerprint.py        # about 40 s
"""

from __future__ import annotations

import hashlib

import bench_lidar
import bench_loop
import numpy as np

from nav_stack.mapping.ndt_mapping import NdtMapper
from orchard_sim.sensors.lidar import Lidar

TIMINGS = ("rtf", "_p50", "_p95")
"""Metrics that are wall-clock measurements (left out of the fingerprints)."""


def _digest(arrays: list[np.ndarray]) -> str:
    h = hashlib.sha256()
    for array in arrays:
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()[:16]


def lidar_fingerprint(profile: str) -> str:
    """The scans of bench_lidar's drive (its first 20: five at each of its four places)."""
    arrays: list[np.ndarray] = []
    measure = Lidar.measure_labelled

    def recording(self: Lidar, *args, **kwargs):  # type: ignore[no-untyped-def]
        scan, labels = measure(self, *args, **kwargs)
        arrays.extend(
            [scan.points_m, scan.range_m, scan.ring, scan.azimuth_rad, scan.time_offset_s]
        )
        arrays.extend([labels.category, labels.element])
        if scan.intensity is not None:
            arrays.append(scan.intensity)
        return scan, labels

    per_place = bench_lidar.SCANS_PER_PLACE
    Lidar.measure_labelled = recording  # type: ignore[method-assign]
    bench_lidar.SCANS_PER_PLACE = 5
    try:
        bench_lidar.scan_times_ms(400, profile, 2)
    finally:
        Lidar.measure_labelled = measure  # type: ignore[method-assign]
        bench_lidar.SCANS_PER_PLACE = per_place
    return _digest(arrays)


def loop_fingerprint(localizer: str, profile: str) -> str:
    """Every metric of bench_loop's 20 s run but the wall-clock ones, to the last bit."""
    _, metrics = bench_loop.loop_rtf(False, profile, localizer)
    kept = sorted(
        (name, float(value).hex())
        for name, value in metrics.items()
        if not any(mark in name for mark in TIMINGS)
    )
    return hashlib.sha256(repr(kept).encode()).hexdigest()[:16]


def map_fingerprint() -> str:
    """Every NDT map the riding mapper registered to, its poses, scores and written cloud."""
    arrays: list[np.ndarray] = []
    rebuild = NdtMapper._rebuild

    def recording(self: NdtMapper, at: np.ndarray) -> None:
        rebuild(self, at)
        m = self.map.ndt_map
        arrays.extend([m.keys, m.mean_m, m.info, m.count])

    NdtMapper._rebuild = recording  # type: ignore[method-assign]
    try:
        _, mapper, _ = bench_loop.mapping_drive()
    finally:
        NdtMapper._rebuild = rebuild  # type: ignore[method-assign]
    for _, translation, quat in mapper.poses:
        arrays.extend([translation, quat])
    arrays.extend([np.asarray(mapper.scores), mapper.georeferenced_points()])
    return _digest(arrays)


def main() -> None:
    for profile in ("ideal", "field"):
        print(f"lidar {profile}: {lidar_fingerprint(profile)}", flush=True)
    for localizer, profile in (("gnss_ins_ekf", "field"), ("gnss_ins_ekf", "ideal")):
        print(f"loop {localizer} {profile}: {loop_fingerprint(localizer, profile)}", flush=True)
    print(f"loop ndt field: {loop_fingerprint('ndt', 'field')}", flush=True)
    print(f"map: {map_fingerprint()}", flush=True)


if __name__ == "__main__":
    main()
