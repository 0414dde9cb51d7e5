"""The tag study's tables: the map table from the map folders, and the report's Markdown.

REPORT.md quotes these tables; printing them from the committed CSVs keeps every figure in
the report reproducible from the repo (``make tag-study`` runs both)::

    python -m orchard_sim.viz.tag_study_tables maps results/tag_map TABLES/map.csv
    python -m orchard_sim.viz.tag_study_tables report scenarios/papers/april_lio_sam/tables

``maps`` reads every ``seed-N/METHOD`` map folder (``orchard-sim map --method A,B,...
--seed N --out MAPS/seed-N`` writes one per method) into one CSV row each. The tables
folder holds ``<sweep>.csv`` (a sweep's ``aggregate.csv``) and ``<sweep>_runs.csv`` (its
``results.csv``) for the sweeps ``spacing``, ``spacing_greenhouse`` and ``speed``,
``map.csv`` and ``stability.csv`` (:mod:`orchard_sim.harness.tag_stability`).
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from nav_stack.atomic_io import atomic_file
from orchard_sim.viz.study_tables import Row, find_row, markdown_table, mean_sd, read_table

MAP_METHODS = ("lio_sam", "april_lio_sam", "lio_sam_gnss", "ndt")

MAP = (
    # label, metric, scale to the unit shown, digits, the study's figure
    ("X error at 7 reference trunks, RMS (m)", "map_ref7_x_rmse", 1.0, 3, "0.316 / 0.049"),
    ("Y error at 7 reference trunks, RMS (m)", "map_ref7_y_rmse", 1.0, 3, "0.372 / 0.057"),
    ("X error of all matched trunks, RMS (m)", "map_trunk_x_rmse", 1.0, 3, "—"),
    ("Y error of all matched trunks, RMS (m)", "map_trunk_y_rmse", 1.0, 3, "—"),
    ("along-row distance error (3 m), mean (cm)", "map_along_error_mean", 100.0, 1, "—"),
    ("across-row distance error (6 m), mean (cm)", "map_across_error_mean", 100.0, 1, "—"),
    ("RMS distance to the true geometry (cm)", "map_rmse", 100.0, 1, "—"),
    ("trunks matched (%)", "map_trunks_matched_fraction", 100.0, 0, "—"),
    ("loop closures (per map)", "mapping_loop_closures", 1.0, 1, "—"),
)

SPACING = (
    ("X mean (cm)", "loc_x_mean", 100.0, 1),
    ("X max (cm)", "loc_x_max", 100.0, 1),
    ("X SD (cm)", "loc_x_sd", 100.0, 1),
    ("Y mean (cm)", "loc_y_mean", 100.0, 1),
    ("Y max (cm)", "loc_y_max", 100.0, 1),
    ("Y SD (cm)", "loc_y_sd", 100.0, 1),
    ("RMSE (cm)", "loc_ate_horizontal_rmse", 100.0, 1),
    ("tag mode (%)", "loc_mode_tag_fraction", 100.0, 0),
)
STUDY_SPACING_RMSE_M = {"3": 0.060, "5": 0.069, "7": 0.084, "10": 0.098}

SPEED = (
    ("lateral deviation from the path, mean (cm)", "tracking_lateral_mean", 100.0, 1, "~4-5 cm"),
    ("lateral deviation, max (cm)", "tracking_lateral_max", 100.0, 1, "—"),
    ("heading to the path, mean (°)", "tracking_heading_mean", 1.0, 2, "~2°"),
    ("estimate's lateral error, mean (cm)", "loc_lateral_mean", 100.0, 1, "—"),
    ("estimate's heading error, mean (°)", "loc_heading_mean", 1.0, 2, "—"),
    ("horizontal error, RMS (cm)", "loc_ate_horizontal_rmse", 100.0, 1, "—"),
    ("route completed (share of runs)", "route_completed", 1.0, 2, "—"),
)


def collect_maps(folder: Path) -> list[dict[str, Any]]:
    """One row per ``seed-N/METHOD`` map folder under ``folder`` (sorted by method, seed)."""
    rows = []
    for path in sorted(folder.glob("seed-*/*/map_metrics.json")):
        method, seed = path.parent.name, path.parent.parent.name.removeprefix("seed-")
        if not seed.isdigit():
            continue
        stored = json.loads(path.read_text())
        row: dict[str, Any] = {"method": method, "seed": int(seed)}
        row.update({name: entry["value"] for name, entry in stored.items()})
        rows.append(row)
    return sorted(rows, key=lambda r: (r["method"], r["seed"]))


def write_rows(rows: list[dict[str, Any]], path: Path) -> None:
    """Rows as CSV (the union of their columns), written atomically."""
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    with atomic_file(path) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()})


def _over_seeds(rows: list[Row], metric: str, scale: float, digits: int) -> str:
    values = np.array([float(r[metric]) for r in rows if r.get(metric) not in (None, "")])
    values = values[np.isfinite(values)] * scale
    if not len(values):
        return "—"
    return f"{values.mean():.{digits}f} ± {values.std():.{digits}f}"


def map_table(tables: Path) -> str:
    """The map-accuracy test: each method's maps, mean ± SD over the seeds."""
    rows = read_table(tables / "map.csv")
    by_method = {m: [r for r in rows if r["method"] == m] for m in MAP_METHODS}
    body = [
        [label, study] + [_over_seeds(by_method[m], metric, scale, d) for m in MAP_METHODS]
        for label, metric, scale, d, study in MAP
    ]
    seeds = {m: len(v) for m, v in by_method.items()}
    header = ["", "study (LIO-SAM / with tags)"] + [f"{m} ({seeds[m]} maps)" for m in MAP_METHODS]
    return markdown_table(header, body)


def spacing_table(tables: Path, sweep: str) -> str:
    """The spacing test of one sweep: a row per spacing beside the study's RMSE."""
    rows = read_table(tables / f"{sweep}.csv")
    body = []
    for spacing, study in STUDY_SPACING_RMSE_M.items():
        row = find_row(rows, **{"orchard.tags.spacing_m": spacing})
        cells = [mean_sd(row, metric, scale, d) for _, metric, scale, d in SPACING]
        body.append([f"{spacing} m", f"{100 * study:.1f}", *cells])
    header = ["spacing", "study RMSE (cm)"] + [label for label, *_ in SPACING]
    return markdown_table(header, body)


def speed_table(tables: Path) -> str:
    """The navigation test: a column per speed (0.3 m/s: the orchard spacing sweep's 5 m)."""
    rows = read_table(tables / "speed.csv")
    spacing = read_table(tables / "spacing.csv")
    speeds = ("0.2", "0.3", "0.4")
    columns = [
        find_row(spacing, **{"orchard.tags.spacing_m": "5"})
        if s == "0.3"
        else find_row(rows, **{"robot.speed_mps": s})
        for s in speeds
    ]
    body = [
        [label, study] + [mean_sd(row, metric, scale, d) for row in columns]
        for label, metric, scale, d, study in SPEED
    ]
    return markdown_table(["", "study"] + [f"{s} m/s" for s in speeds], body)


def stability_table(tables: Path) -> str:
    """Detection rate and position error per condition, over the seeds."""
    rows = read_table(tables / "stability.csv")
    body = []
    seen: list[tuple[str, str]] = []
    for row in rows:
        key = (row["factor"], row["value"])
        if key not in seen:
            seen.append(key)
    for factor, value in seen:
        mine = [r for r in rows if (r["factor"], r["value"]) == (factor, value)]
        frames = sum(int(r["frames"]) for r in mine)
        detected = sum(int(r["detected"]) for r in mine)
        body.append(
            [
                factor,
                value,
                f"{100 * detected / frames:.0f} % ({detected}/{frames})",
                _over_seeds(mine, "position_error_mean_mm", 1.0, 1),
                _over_seeds(mine, "position_error_max_mm", 1.0, 1),
            ]
        )
    header = ["factor", "value", "detected", "position error, mean (mm)", "max (mm)"]
    return markdown_table(header, body)


def main(argv: list[str]) -> int:
    """Command line (module docstring); exit 2 with one line on bad arguments."""
    if len(argv) == 3 and argv[0] == "maps":
        folder, out = Path(argv[1]), Path(argv[2])
        rows = collect_maps(folder)
        if not rows:
            print(f"tag_study_tables: error: {folder}: no seed-N/METHOD maps", file=sys.stderr)
            return 2
        write_rows(rows, out)
        return 0
    if len(argv) == 2 and argv[0] == "report":
        tables = Path(argv[1])
        if not (tables / "spacing.csv").exists():
            print(f"tag_study_tables: error: {tables}: no spacing.csv", file=sys.stderr)
            return 2
        sections = [
            ("Map accuracy (mapping drive at 1 m/s)", map_table(tables)),
            ("Tag spacing, orchard", spacing_table(tables, "spacing")),
            ("Tag spacing, greenhouse-like scene", spacing_table(tables, "spacing_greenhouse")),
            ("Navigation at 0.2-0.4 m/s", speed_table(tables)),
            ("Detection stability", stability_table(tables)),
        ]
        for title, text in sections:
            print(f"### {title}\n\n{text}\n")
        return 0
    print(
        "usage: python -m orchard_sim.viz.tag_study_tables maps MAPS_FOLDER OUT.csv | "
        "report TABLES_FOLDER",
        file=sys.stderr,
    )
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
