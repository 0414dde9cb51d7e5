"""Reports of runs and sweeps: ``report.md`` and PNG plots (matplotlib), to look at.

``orchard-sim report FOLDER`` takes a sweep folder (``results.csv``, ``aggregate.csv``,
``runs/``) or one run's folder, and writes into it:

- ``trajectories.png``: the orchard plan (trees, posts) with the true and estimated paths;
- ``errors_over_distance.png``: localization lateral and heading error along the distance;
- ``error_boxplots.png``: box plots of lateral localization, tracking and heading error per
  grid point, all seeds pooled (the form the reference studies use);
- ``gnss_fix_state.png``: where the GNSS fixes were fixed, float, single or none;
- ``report.md``: the aggregate table (mean ± SD over seeds) and the plots.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import yaml

from nav_stack.atomic_io import atomic_file
from nav_stack.geometry import geodetic_to_enu, polyline_arc_length, quat_yaw_rad, wrap_angle
from nav_stack.planning.path import PlannedPath
from orchard_sim.config import ScenarioError
from orchard_sim.scoring.navigation import project_on_path
from orchard_sim.sim.truth import GroundTruth, read_tum

TABLE_METRICS = (
    ("tracking_lateral_mean", "m", 100.0, "cm"),
    ("tracking_lateral_max", "m", 100.0, "cm"),
    ("loc_lateral_mean", "m", 100.0, "cm"),
    ("loc_lateral_sd", "m", 100.0, "cm"),
    ("loc_heading_mean", "deg", 1.0, "°"),
    ("loc_heading_sd", "deg", 1.0, "°"),
    ("loc_ate_rmse", "m", 100.0, "cm"),
    ("distance_accuracy", "%", 1.0, "%"),
    ("completion", "fraction", 100.0, "%"),
    ("gnss_fixed_fraction", "fraction", 100.0, "%"),
    ("collisions", "count", 1.0, ""),
    ("rtf", "x", 1.0, "x"),
)
FIX_COLOURS = {
    4: ("tab:blue", "RTK fixed"),
    5: ("tab:cyan", "RTK float"),
    2: ("tab:purple", "DGPS"),
    1: ("tab:red", "single"),
    0: ("black", "none"),
}
"""Fix states by GGA quality: none of them the trees' green or the posts' grey."""

TREE_COLOUR, POST_COLOUR = "tab:green", "0.55"


def _legend_outside(ax: plt.Axes) -> None:
    """The axes' legend to their right, off the data."""
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)


class ReportError(ScenarioError):
    """A folder that is neither a run nor a sweep."""


@dataclass
class RunData:
    """What the plots need from one run folder."""

    label: str
    folder: Path
    truth: GroundTruth
    est_time_s: np.ndarray
    est_position_m: np.ndarray
    est_yaw_rad: np.ndarray
    path: PlannedPath | None
    config: dict


def _load_path(path_csv: Path) -> PlannedPath | None:
    if not path_csv.exists():
        return None
    table = np.atleast_2d(np.loadtxt(path_csv, delimiter=",", skiprows=1))
    return PlannedPath(
        points_xy_m=table[:, 1:3],
        heading_rad=table[:, 3],
        curvature_per_m=table[:, 4],
        arc_length_m=table[:, 0],
        speed_mps=table[:, 5],
        in_turn=table[:, 6] > 0.5,
    )


def load_run(folder: Path, label: str) -> RunData:
    """Read one run's folder."""
    truth = GroundTruth.load_npz(folder / "truth.npz")
    if (folder / "estimate.tum").stat().st_size:
        t, xyz, quat = read_tum(folder / "estimate.tum")
    else:
        t, xyz, quat = np.zeros(0), np.zeros((0, 3)), np.zeros((0, 4))
    yaw = np.unwrap(quat_yaw_rad(quat.reshape(-1, 4)))
    config = yaml.safe_load((folder / "config.yaml").read_text())
    return RunData(label, folder, truth, t, xyz, yaw, _load_path(folder / "path.csv"), config)


def _sweep_runs(folder: Path) -> tuple[list[dict[str, str]], dict[str, list[str]]]:
    """The results table and the run ids of each grid point (in order)."""
    with (folder / "results.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    paths = json.loads((folder / "sweep.json").read_text())["override_paths"]
    points: dict[str, list[str]] = {}
    for row in rows:
        if row["status"] not in ("ok", "resumed"):
            continue
        label = ", ".join(f"{p.split('.')[-1]}={row[p]}" for p in paths if p != "seed") or "all"
        points.setdefault(label, []).append(row["run_id"])
    return rows, points


def _errors(run: RunData) -> dict[str, np.ndarray]:
    """Per-sample errors: distance travelled, loc lateral (m), heading (deg), tracking (m)."""
    truth = run.truth
    out: dict[str, np.ndarray] = {}
    if len(run.est_time_s):
        position = np.column_stack(
            [np.interp(run.est_time_s, truth.time_s, truth.position_m[:, k]) for k in range(2)]
        )
        yaw = np.interp(run.est_time_s, truth.time_s, truth.yaw_rad())
        err = run.est_position_m[:, :2] - position
        if run.path is not None:
            _, _, tangent = project_on_path(run.path, position)
        else:
            tangent = np.column_stack([np.cos(yaw), np.sin(yaw)])
        out["loc_lateral_m"] = tangent[:, 0] * err[:, 1] - tangent[:, 1] * err[:, 0]
        out["heading_deg"] = np.degrees(wrap_angle(run.est_yaw_rad - yaw))
        out["distance_m"] = polyline_arc_length(position)
    if run.path is not None:
        speed = np.linalg.norm(truth.linear_velocity_mps[:, :2], axis=1)
        _, lateral, _ = project_on_path(run.path, truth.position_m[speed > 0.05, :2])
        out["tracking_m"] = lateral
    return out


def _plan(ax: plt.Axes, run: RunData) -> None:
    survey = run.folder / "orchard.csv"
    if survey.exists():
        with survey.open(newline="") as handle:
            rows = list(csv.DictReader(handle))
        for kind, colour, size, marker in (
            ("tree", TREE_COLOUR, 10, "o"),
            ("post", POST_COLOUR, 6, "s"),
        ):
            xy = np.array([[float(r["x_m"]), float(r["y_m"])] for r in rows if r["kind"] == kind])
            if len(xy):
                ax.scatter(xy[:, 0], xy[:, 1], c=colour, s=size, marker=marker, label=f"{kind}s")
    if run.path is not None:
        ax.plot(*run.path.points_xy_m.T, color="tab:orange", lw=1, ls="--", label="planned path")


def _gnss_panel(ax: plt.Axes, run: RunData) -> None:
    """One run's fixes over its orchard plan, coloured by fix state (share in the legend)."""
    _plan(ax, run)
    gnss = run.folder / "gnss.csv"
    if gnss.exists():
        table = np.atleast_2d(np.loadtxt(gnss, delimiter=",", skiprows=1))
        origin = run.config["sensors"]["gnss"]
        fix_enu = geodetic_to_enu(
            table[:, 1],
            table[:, 2],
            table[:, 3],
            (
                origin["origin_latitude_deg"],
                origin["origin_longitude_deg"],
                origin["origin_height_m"],
            ),
        )
        # Fixes of no quality carry no position: put them at the true antenna (truth side).
        none = table[:, 4] == 0
        east = np.where(none, fix_enu[:, 0] - table[:, 9], fix_enu[:, 0])
        north = np.where(none, fix_enu[:, 1] - table[:, 10], fix_enu[:, 1])
        for quality, (colour, name) in FIX_COLOURS.items():
            mask = table[:, 4] == quality
            if mask.any():
                ax.scatter(
                    east[mask], north[mask], s=8, c=colour, label=f"{name} ({mask.mean():.0%})"
                )
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")


def write_report(folder: str | Path, reference: str | Path | None = None) -> Path:
    """Write the plots and ``report.md`` into ``folder``; returns the report's path.

    ``reference`` is a YAML file of a study's figures (see
    ``scenarios/papers/ndt_trellis/study.yaml``): the report then puts the simulated means
    beside them, grid point by grid point.

    Raises:
        ReportError: If the folder is neither a sweep's nor a run's.
    """
    folder = Path(folder)
    if (folder / "results.csv").exists():
        rows, points = _sweep_runs(folder)
        runs = {
            label: [load_run(folder / "runs" / rid, label) for rid in ids]
            for label, ids in points.items()
        }
        name = json.loads((folder / "sweep.json").read_text()).get("name", folder.name)
        title = f"Sweep {name}: {len(rows)} runs, {len(points)} grid points"
    elif (folder / "metrics.json").exists():
        rows, runs = [], {"run": [load_run(folder, "run")]}
        only = runs["run"][0].config
        title = f"Run {only.get('name', folder.name)} (seed {only.get('seed', 0)})"
    else:
        raise ReportError(f"{folder}: neither a sweep (results.csv) nor a run (metrics.json)")
    if not runs:
        raise ReportError(f"{folder}: no finished run to report on")
    errors = {label: [_errors(r) for r in members] for label, members in runs.items()}
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    # Trajectories over the plan: the first seed of each grid point.
    fig, ax = plt.subplots(figsize=(11, 6), layout="constrained")
    first = next(iter(runs.values()))[0]
    _plan(ax, first)
    for i, (label, members) in enumerate(runs.items()):
        run = members[0]
        colour = colours[i % len(colours)]
        ax.plot(*run.truth.position_m[:, :2].T, color=colour, lw=1.5, label=f"truth {label}")
        if len(run.est_time_s):
            ax.plot(
                *run.est_position_m[:, :2].T,
                color=colour,
                lw=0.8,
                ls=":",
                label=f"estimate {label}",
            )
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{title}\ntruth (solid) and estimate (dotted) over the orchard plan")
    _legend_outside(ax)
    _save(fig, folder / "trajectories.png")

    # Errors over distance.
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 6), sharex=True, layout="constrained")
    for i, (label, errs) in enumerate(errors.items()):
        e = errs[0]
        if "distance_m" in e:
            colour = colours[i % len(colours)]
            ax1.plot(e["distance_m"], 100 * e["loc_lateral_m"], color=colour, lw=0.8, label=label)
            ax2.plot(e["distance_m"], e["heading_deg"], color=colour, lw=0.8, label=label)
    ax1.set_ylabel("lateral error (cm)")
    ax2.set_ylabel("heading error (°)")
    ax2.set_xlabel("distance travelled (m)")
    ax1.set_title(f"{title}\nlocalization error along the run (first seed of each grid point)")
    _legend_outside(ax1)
    _save(fig, folder / "errors_over_distance.png")

    # Box plots per grid point, seeds pooled.
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.5), layout="constrained")
    labels = list(errors)
    for ax, key, scale, unit, name in (
        (axes[0], "loc_lateral_m", 100.0, "|lateral localization error| (cm)", "localization"),
        (axes[1], "tracking_m", 100.0, "|tracking error| (cm)", "path tracking"),
        (axes[2], "heading_deg", 1.0, "|heading error| (°)", "heading"),
    ):
        data = [
            np.abs(np.concatenate([e[key] for e in errors[label] if key in e] or [np.zeros(0)]))
            * scale
            for label in labels
        ]
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right", fontsize=7)
        ax.set_xlabel("grid point")
        ax.set_ylabel(unit)
        ax.set_title(name, fontsize=9)
    fig.suptitle(f"{title}: error distributions per grid point (all seeds)")
    _save(fig, folder / "error_boxplots.png")

    # GNSS fix state along the route: one panel per grid point (its first seed).
    fig, axes = plt.subplots(
        1, len(runs), figsize=(5.5 * len(runs) + 2.0, 6), squeeze=False, layout="constrained"
    )
    for ax, (label, members) in zip(axes[0], runs.items(), strict=True):
        _gnss_panel(ax, members[0])
        ax.set_title(f"{label}, seed {members[0].config.get('seed', 0)}", fontsize=9)
        # Each panel's own shares, below it (off the data).
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3)
    fig.suptitle(f"{title}: GNSS fix state along the route")
    _save(fig, folder / "gnss_fix_state.png")

    report = folder / "report.md"
    lines = [f"# {title}", ""]
    lines += _aggregate_table(folder, runs)
    if reference is not None:
        lines += ["", *_reference_table(Path(reference), runs)]
    lines += [
        "",
        "## Plots",
        "",
        "![trajectories](trajectories.png)",
        "",
        "![errors over distance](errors_over_distance.png)",
        "",
        "![error box plots](error_boxplots.png)",
        "",
        "![GNSS fix state](gnss_fix_state.png)",
        "",
    ]
    failed = [r for r in rows if r["status"] not in ("ok", "resumed")]
    if failed:
        lines += ["## Runs that did not finish", ""]
        lines += [f"- `{r['run_id']}`: {r['status']}: {r['error']}" for r in failed]
        lines.append("")
    with atomic_file(report) as tmp:
        tmp.write_text("\n".join(lines))
    return report


def _aggregate_table(folder: Path, runs: dict[str, list[RunData]]) -> list[str]:
    header = (
        "| grid point | runs | "
        + " | ".join(f"{name} ({unit})" if unit else name for name, _, _, unit in TABLE_METRICS)
        + " |"
    )
    lines = [
        "## Aggregates (mean ± SD over seeds)",
        "",
        header,
        "|" + "---|" * (len(TABLE_METRICS) + 2),
    ]
    for label, members in runs.items():
        values = [json.loads((r.folder / "metrics.json").read_text()) for r in members]
        cells = []
        for name, _, scale, _ in TABLE_METRICS:
            v = np.array([m[name]["value"] for m in values if name in m], dtype=float) * scale
            v = v[np.isfinite(v)]
            cells.append(
                f"{v.mean():.2f} ± {v.std(ddof=1) if len(v) > 1 else 0:.2f}" if len(v) else "—"
            )
        lines.append(f"| {label} | {len(members)} | " + " | ".join(cells) + " |")
    return lines


def _reference_table(path: Path, runs: dict[str, list[RunData]]) -> list[str]:
    """Simulated mean ± SD beside a study's figure, per matching grid point.

    A row's ``grid`` names the grid points it applies to by their ``name=value`` parts (all
    must be in the point's label; empty for every point), or a list of such alternatives.
    """
    try:
        spec = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ReportError(f"{path}: cannot read the reference: {error}") from None
    if not isinstance(spec, dict) or not isinstance(spec.get("rows"), list):
        raise ReportError(f"{path}: rows: must be a list of {{metric, grid, study, op, bound}}")
    lines = [
        f"## Beside the study: {spec.get('title', path.stem)}",
        "",
        "| metric | grid point | study | simulated (mean ± SD over seeds) | agrees |",
        "|---|---|---|---|---|",
    ]
    for i, row in enumerate(spec["rows"]):
        if not isinstance(row, dict) or "metric" not in row:
            raise ReportError(f"{path}: rows[{i}]: must be a mapping with a metric")
        wanted = row.get("grid", "")
        alternatives = wanted if isinstance(wanted, list) else [wanted]
        for label, members in runs.items():
            parts = set(label.split(", "))
            if not any(set(filter(None, str(a).split(", "))) <= parts for a in alternatives):
                continue
            values = []
            for run in members:
                metrics = json.loads((run.folder / "metrics.json").read_text())
                if row["metric"] in metrics:
                    values.append(float(metrics[row["metric"]]["value"]))
            v = np.array(values, dtype=float)
            v = v[np.isfinite(v)]
            if not len(v):
                continue
            mean, sd = float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0
            bound, op = row.get("bound"), row.get("op", "")
            if op == "<" and bound is not None:
                agrees = "yes" if mean < bound else "no"
            elif op == "~" and bound is not None:
                agrees = "within 50 %" if abs(mean - bound) <= 0.5 * abs(bound) else "no"
            else:
                agrees = ""
            lines.append(
                f"| {row['metric']} | {label} | {row.get('study', '')} | "
                f"{mean:.4g} ± {sd:.2g} | {agrees} |"
            )
    return lines


def _save(fig: plt.Figure, path: Path) -> None:
    with atomic_file(path) as tmp:
        fig.savefig(tmp, dpi=110)
        plt.close(fig)
