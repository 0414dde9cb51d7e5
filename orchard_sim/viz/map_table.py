"""The accuracy of the prior maps a sweep's runs used, as one CSV row per map.

A sweep's runs find their maps in the map cache by :func:`~orchard_sim.harness.prior_map.map_hash`;
this module looks each run's map up the same way and scores it again from its PCD files with
today's :func:`~orchard_sim.scoring.map_accuracy.map_metrics` (so a metric added since the
map was built is in the table; ``mapping_score_mean`` comes from its ``map_metrics.json``),
one row beside the run's overrides (a map shared by several runs is written once)::

    python -m orchard_sim.viz.map_table SWEEP.yaml OUT.csv   # $ORCHARD_SIM_CACHE as for the sweep
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path
from typing import Any

from nav_stack.atomic_io import atomic_file
from nav_stack.mapping.pcd import PcdError, read_pcd
from orchard_sim.config import Scenario, ScenarioError, scenario_from_dict
from orchard_sim.harness.nav_setup import needs_prior_map
from orchard_sim.harness.prior_map import cache_dir, map_hash
from orchard_sim.harness.sweep import load_sweep
from orchard_sim.scoring.map_accuracy import map_metrics
from orchard_sim.scoring.metrics import Metric
from orchard_sim.seeding import world_rng
from orchard_sim.world import make_layout


def map_rows(sweep_path: str | Path) -> list[dict[str, Any]]:
    """One row per cached map the sweep's runs use: the map's hash, overrides, metrics."""
    sweep = load_sweep(sweep_path)
    rows: dict[str, dict[str, Any]] = {}
    for run in sweep.runs:
        scenario = scenario_from_dict(run.scenario, run.run_id)
        if not needs_prior_map(scenario):
            continue
        key = map_hash(scenario)
        metrics_path = cache_dir() / key / "map_metrics.json"
        needed = (
            metrics_path,
            metrics_path.parent / "trellis.pcd",
            metrics_path.parent / "raw.pcd",
        )
        if key in rows or not all(path.exists() for path in needed):
            continue
        stored = json.loads(metrics_path.read_text())
        overrides = {k: v for k, v in run.overrides.items() if not k.startswith("nav.")}
        row: dict[str, Any] = {"map": key, **overrides}
        row.update({name: entry["value"] for name, entry in stored.items()})
        row.update({name: m.value for name, m in _score(scenario, metrics_path.parent).items()})
        rows[key] = row
    return list(rows.values())


def _score(scenario: Scenario, folder: Path) -> dict[str, Metric]:
    """The map in ``folder`` scored against the orchard its mapping drive saw."""
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))  # before any changes
    return map_metrics(read_pcd(folder / "trellis.pcd"), read_pcd(folder / "raw.pcd"), layout)


def write_map_table(sweep_path: str | Path, out_csv: str | Path) -> int:
    """Write :func:`map_rows` as CSV (atomically); returns the number of maps."""
    rows = map_rows(sweep_path)
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    with atomic_file(Path(out_csv)) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()})
    return len(rows)


def main(argv: list[str]) -> int:
    """Command line: exit 2 with one line on bad input or an unwritable output.

    Bad input: a sweep file that does not load, or a cached map whose cloud cannot be read.
    """
    if len(argv) != 2:
        print("usage: python -m orchard_sim.viz.map_table SWEEP.yaml OUT.csv", file=sys.stderr)
        return 2
    try:
        count = write_map_table(argv[0], argv[1])
    except (ScenarioError, PcdError) as error:
        print(f"map_table: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"map_table: error: {argv[1]}: {error.strerror}", file=sys.stderr)
        return 2
    print(f"{count} maps -> {argv[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
