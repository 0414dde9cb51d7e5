"""The ICP study's report tables (Markdown) from the CSV tables ``make icp-study`` writes.

REPORT.md quotes these tables; printing them from the committed CSVs keeps every figure in
the report reproducible from the repo::

    python -m orchard_sim.viz.icp_study_tables scenarios/papers/sift_icp_ins/tables

The folder holds ``<sweep>.csv`` (a sweep's ``aggregate.csv``), ``<sweep>_runs.csv`` (its
``results.csv``) and ``<sweep>_error_growth.csv`` (:mod:`orchard_sim.viz.error_growth`) for
the sweeps ``comparison`` and ``speed``, and ``obstacles.csv`` / ``obstacles_runs.csv`` for the
obstacle course.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from orchard_sim.viz.study_tables import (
    find_row,
    markdown_table,
    mean_sd,
    per_seed,
    read_table,
)

FINISHED = ("ok", "resumed")
"""Statuses of a finished run in ``results.csv`` (run now, or kept by ``--resume``)."""

LOCALIZERS = ("ins_only", "gnss_ins_ekf", "kiss_icp_ins", "sift_icp_ins", "ndt")

POSITIONING = (
    # label, metric, scale to the unit shown, digits, the study's figure
    ("horizontal error at the end (m)", "loc_horizontal_final", 1.0, 2, "0.3 m"),
    ("horizontal error, RMS (m)", "loc_ate_horizontal_rmse", 1.0, 2, "—"),
    ("horizontal error, max (m)", "loc_horizontal_max", 1.0, 2, "—"),
    ("lateral error to the path, mean (cm)", "loc_lateral_mean", 100.0, 1, "—"),
    ("roll error, mean (°)", "loc_roll_mean", 1.0, 2, "reported, not in the summary"),
    ("pitch error, mean (°)", "loc_pitch_mean", 1.0, 2, "reported, not in the summary"),
    ("yaw error, mean (°)", "loc_heading_mean", 1.0, 2, "reported, not in the summary"),
    ("distance accuracy (%)", "distance_accuracy", 1.0, 1, "84.88 %"),
    ("duration accuracy (%)", "duration_accuracy", 1.0, 1, "97.63 %"),
    ("route completed (share of runs)", "route_completed", 1.0, 2, "—"),
    ("collisions (per run)", "collisions", 1.0, 1, "—"),
    ("RTK-fixed fixes (%)", "gnss_fixed_fraction", 100.0, 0, "RTK lost for long stretches"),
    ("time in RTK mode (%)", "loc_mode_rtk_fraction", 100.0, 0, "—"),
    ("time in LiDAR mode (%)", "loc_mode_lidar_fraction", 100.0, 0, "—"),
    ("time lost (%)", "loc_mode_lost_fraction", 100.0, 0, "—"),
)

SPEED = (
    ("horizontal error at the end (m)", "loc_horizontal_final", 1.0, 2),
    ("horizontal error, RMS (m)", "loc_ate_horizontal_rmse", 1.0, 2),
    ("yaw error, mean (°)", "loc_heading_mean", 1.0, 2),
    ("distance accuracy (%)", "distance_accuracy", 1.0, 1),
    ("duration accuracy (%)", "duration_accuracy", 1.0, 1),
    ("tracking error, mean (cm)", "tracking_lateral_mean", 100.0, 1),
)


OBSTACLE_LOCALIZERS = ("kiss_icp_ins", "sift_icp_ins", "ndt", "lio_sam")

OBSTACLES = (
    # label, metric, scale, digits
    ("collisions with anything (per run)", "collisions", 1.0, 2),
    ("collisions with obstacles (per run)", "collisions_obstacles", 1.0, 2),
    ("clearance to obstacles, smallest (m)", "min_clearance_obstacles", 1.0, 2),
    ("clearance to trunks and posts, smallest (m)", "min_clearance", 1.0, 2),
    ("stops (per run)", "stops", 1.0, 1),
    ("time lost to the obstacles (s)", "time_lost_s", 1.0, 1),
    ("route completed (share of runs)", "route_completed", 1.0, 2),
    ("completion (fraction of the path)", "completion", 1.0, 3),
    ("horizontal error, RMS (m)", "loc_ate_horizontal_rmse", 1.0, 2),
    ("local planning p95 (ms)", "local_planner_p95", 1.0, 1),
)


def obstacles_table(tables: Path) -> str:
    """The obstacle course per LiDAR localizer: mean ± SD over the seeds, and the worst."""
    rows = read_table(tables / "obstacles.csv")
    columns = [(n, find_row(rows, **{"nav.localizer": n})) for n in OBSTACLE_LOCALIZERS]
    body = []
    for label, metric, scale, digits in OBSTACLES:
        cells = [label]
        for _, row in columns:
            cell = mean_sd(row, metric, scale, digits)
            worst = (
                "min"
                if metric.startswith(("min_clearance", "route_completed", "completion"))
                else "max"
            )
            value = None if row is None else row.get(f"{metric}_{worst}")
            if value not in (None, "") and not math.isnan(float(value)):
                cell += f" ({worst} {float(value) * scale:.{digits}f})"
            cells.append(cell)
        body.append(cells)
    return markdown_table([""] + [name for name, _ in columns], body)


def comparison_table(tables: Path) -> str:
    """Every localizer at 1 m/s beside the study's figures (mean ± SD over the seeds)."""
    rows = read_table(tables / "comparison.csv")
    columns = [(name, find_row(rows, **{"nav.localizer": name})) for name in LOCALIZERS]
    body = [
        [label, study] + [mean_sd(row, metric, scale, digits) for _, row in columns]
        for label, metric, scale, digits, study in POSITIONING
    ]
    return markdown_table(["", "study"] + [name for name, _ in columns], body)


def speed_table(tables: Path) -> str:
    """The two LiDAR-inertial filters at 0.5, 1 and 1.5 m/s (1 m/s from the comparison)."""
    comparison = read_table(tables / "comparison.csv")
    speed = read_table(tables / "speed.csv")
    columns = []
    for name in ("kiss_icp_ins", "sift_icp_ins"):
        for value in ("0.5", "1", "1.5"):
            if value == "1":
                row = find_row(comparison, **{"nav.localizer": name})
            else:
                row = find_row(speed, **{"nav.localizer": name, "robot.speed_mps": value})
            columns.append((f"{name} {value} m/s", row))
    body = [
        [label] + [mean_sd(row, metric, scale, digits) for _, row in columns]
        for label, metric, scale, digits in SPEED
    ]
    return markdown_table([""] + [name for name, _ in columns], body)


def growth_table(tables: Path, every_s: float = 20.0) -> str:
    """Mean horizontal error (m) every ``every_s`` after the robot started to move."""
    rows = read_table(tables / "comparison_error_growth.csv")
    times = sorted({float(r["time_s"]) for r in rows if float(r["time_s"]) % every_s == 0.0})
    body = []
    for name in LOCALIZERS:
        cells = []
        for t in times:
            row = find_row(rows, **{"nav.localizer": name, "time_s": f"{t:g}"})
            cells.append("—" if row is None else f"{float(row['horizontal_error_mean_m']):.2f}")
        body.append([name, *cells])
    return markdown_table(["localizer"] + [f"{t:g} s" for t in times], body)


def final_by_seed(tables: Path, metric: str, scale: float, digits: int) -> str:
    """A metric of the comparison's runs per localizer and seed."""
    rows = read_table(tables / "comparison_runs.csv")
    body = []
    for name in LOCALIZERS:
        mine = [r for r in rows if r.get("nav.localizer") == name and r.get("status") in FINISHED]
        body.append([name, per_seed(mine, metric, scale, digits)])
    return markdown_table(["localizer", "by seed"], body)


def main(argv: list[str]) -> int:
    """Print the report's tables; exit 2 with one line when the folder has no tables."""
    if len(argv) != 1:
        print("usage: python -m orchard_sim.viz.icp_study_tables TABLES_FOLDER", file=sys.stderr)
        return 2
    tables = Path(argv[0])
    if not (tables / "comparison.csv").exists():
        print(f"icp_study_tables: error: {tables}: no comparison.csv", file=sys.stderr)
        return 2
    sections = [
        ("Positioning under the closed canopy (1.0 m/s)", comparison_table(tables)),
        ("Horizontal error against time (m, mean over the seeds)", growth_table(tables)),
        (
            "Horizontal error at the end by seed (m)",
            final_by_seed(tables, "loc_horizontal_final", 1.0, 2),
        ),
        ("Speed", speed_table(tables)),
    ]
    if (tables / "obstacles.csv").exists():
        sections.append(("Obstacle avoidance (1.0 m/s)", obstacles_table(tables)))
    for title, text in sections:
        print(f"### {title}\n\n{text}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
