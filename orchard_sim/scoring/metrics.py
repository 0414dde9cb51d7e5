"""Metrics of a run: pure functions of ground truth and the model, with names and units."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nav_stack.atomic_io import atomic_file
from nav_stack.messages import FixQuality
from orchard_sim.sensors.suite import SensorLog
from orchard_sim.sim.truth import GroundTruth


@dataclass(frozen=True)
class Metric:
    """A named value with its unit and a one-line description."""

    value: float
    unit: str
    description: str


def run_metrics(
    truth: GroundTruth,
    collisions: int,
    wall_time_s: float,
    route_length_m: float,
    route_completed: bool,
) -> dict[str, Metric]:
    """The metrics every run reports.

    Args:
        truth: Ground truth of the run.
        collisions: Contacts begun between the robot and trunks, leaders, posts or brackets.
        wall_time_s: Wall-clock time of the simulation loop.
        route_length_m: Length of the route the robot was to drive.
        route_completed: Whether it reached the end.
    """
    duration = float(truth.time_s[-1] - truth.time_s[0]) if len(truth) else 0.0
    distance = truth.distance_m()
    return {
        "distance_driven_m": Metric(distance, "m", "horizontal distance driven (truth)"),
        "duration_s": Metric(duration, "s", "simulated time of the run"),
        "mean_speed_mps": Metric(
            distance / duration if duration > 0 else 0.0, "m/s", "distance / duration"
        ),
        "route_length_m": Metric(route_length_m, "m", "length of the route to drive"),
        "route_completed": Metric(float(route_completed), "bool", "1 if the route was finished"),
        "collisions": Metric(
            float(collisions),
            "count",
            "contacts begun with trunks, leaders, posts, brackets, obstacles",
        ),
        "rtf": Metric(
            duration / wall_time_s if wall_time_s > 0 else float("inf"),
            "x",
            "real-time factor: simulated time / wall-clock time",
        ),
    }


def sensor_metrics(log: SensorLog) -> dict[str, Metric]:
    """GNSS availability and accuracy by fix state, and what the other sensors delivered."""
    out: dict[str, Metric] = {}
    fixes = log.readings.get("gnss", [])
    if fixes:
        quality = np.array([int(f.quality) for f in fixes])
        for name, q in (
            ("fixed", FixQuality.RTK_FIXED),
            ("float", FixQuality.RTK_FLOAT),
            ("single", FixQuality.SINGLE),
            ("none", FixQuality.NONE),
        ):
            out[f"gnss_{name}_fraction"] = Metric(
                float(np.mean(quality == q)), "fraction", f"GNSS fixes in state {name}"
            )
        errors = np.array([t.error_enu_m for t in log.truth["gnss"]])
        fixed = quality == FixQuality.RTK_FIXED
        if fixed.any():
            horizontal = np.linalg.norm(errors[fixed, :2], axis=1)
            out["gnss_fixed_horizontal_rmse_m"] = Metric(
                float(np.sqrt(np.mean(horizontal**2))),
                "m",
                "horizontal error of fixed solutions, RMS (wrong fixes included)",
            )
    if log.lidar_returns:
        out["lidar_points_per_scan"] = Metric(
            float(np.mean(log.lidar_returns)), "count", "returns per LiDAR sweep"
        )
    for name, unit in (("imu", "count"), ("wheel_odometry", "count"), ("camera", "count")):
        if name in log.readings:
            out[f"{name}_messages"] = Metric(
                float(len(log.readings[name])), unit, f"{name} messages delivered"
            )
    return out


def write_metrics(metrics: dict[str, Metric], path: str | Path) -> None:
    """Write ``{name: {"value", "unit", "description"}}`` as JSON (atomically)."""
    path = Path(path)
    with atomic_file(path) as tmp:
        payload = {
            name: {"value": m.value, "unit": m.unit, "description": m.description}
            for name, m in metrics.items()
        }
        tmp.write_text(json.dumps(payload, indent=2) + "\n")
