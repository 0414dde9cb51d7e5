"""Command line: ``orchard-sim world`` and ``orchard-sim run``.

Bad input (a scenario or survey that does not validate, an output path that cannot be
written) prints one line naming the file, field and value to stderr and exits with status 2.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, TypeVar

import typer
from rich.console import Console
from rich.table import Table

from orchard_sim.config import ScenarioError, load_scenario
from orchard_sim.world.survey import SurveyError

app = typer.Typer(
    help="MuJoCo digital twin of a Y-trellis pear orchard with an AgileX Scout 2.0.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()

T = TypeVar("T")

ScenarioArg = Annotated[Path, typer.Argument(help="Scenario YAML file.", show_default=False)]
SeedOption = Annotated[
    int | None, typer.Option("--seed", help="Replace the scenario's seed.", min=0)
]


def _fail(message: str) -> None:
    """Print one line to stderr and exit with status 2."""
    print(f"orchard-sim: error: {message}", file=sys.stderr)
    raise typer.Exit(code=2)


def _guard(action: Callable[[], T]) -> T:
    """Run ``action``, turning input errors into a one-line message and exit status 2."""
    try:
        return action()
    except (ScenarioError, SurveyError) as error:
        _fail(str(error))
    except OSError as error:
        _fail(f"{error.filename}: {error.strerror}")
    raise AssertionError("unreachable")


def _check_writable(path: Path, what: str) -> None:
    parent = path.parent if path.parent != Path("") else Path(".")
    if not parent.is_dir():
        _fail(f"{path}: {what}: folder {parent} does not exist")


@app.command()
def world(
    scenario: ScenarioArg,
    export_mjcf: Annotated[
        Path | None, typer.Option("--export-mjcf", help="Write the orchard as MJCF XML.")
    ] = None,
    export_survey: Annotated[
        Path | None, typer.Option("--export-survey", help="Write trees, posts, brackets as CSV.")
    ] = None,
    seed: SeedOption = None,
) -> None:
    """Build the scenario's orchard and describe it; optionally export it."""
    from orchard_sim.seeding import child_generators
    from orchard_sim.world import make_layout
    from orchard_sim.world.build import build_spec
    from orchard_sim.world.build import export_mjcf as write_mjcf
    from orchard_sim.world.survey import export_survey as write_survey

    for path, what in ((export_mjcf, "--export-mjcf"), (export_survey, "--export-survey")):
        if path is not None:
            _check_writable(path, what)
    cfg = _guard(lambda: load_scenario(scenario, seed=seed))
    layout = _guard(lambda: make_layout(cfg.orchard, child_generators(cfg.seed)["world"]))
    spec = build_spec(layout, cfg.robot, physics_step_s=cfg.sim.physics_step_s)
    model = spec.compile()

    table = Table(title=f"orchard of {scenario} (seed {cfg.seed})")
    table.add_column("item")
    table.add_column("count", justify="right")
    for item, count in (
        ("rows", layout.n_rows),
        ("trees", layout.n_trees),
        ("trellis posts", len(layout.post_base_xyz_m)),
        ("wire spans", len(layout.wires.row)),
        ("tags", len(layout.tags.tag_id)),
        ("leaf clusters", len(layout.canopy.tree)),
        ("alleys", len(layout.lanes)),
        ("MuJoCo geoms", model.ngeom),
    ):
        table.add_row(item, str(count))
    console.print(table)
    if export_mjcf is not None:
        _guard(lambda: write_mjcf(spec, export_mjcf))
        console.print(f"wrote {export_mjcf}")
    if export_survey is not None:
        _guard(lambda: write_survey(layout, export_survey))
        console.print(f"wrote {export_survey}")


@app.command()
def run(
    scenario: ScenarioArg,
    out: Annotated[Path, typer.Option("--out", help="Results folder (replaced if present).")],
    seed: SeedOption = None,
) -> None:
    """Run a scenario; write config, ground truth, metrics and sensor logs to --out."""
    from orchard_sim.run import run_scenario

    cfg = _guard(lambda: load_scenario(scenario, seed=seed))
    result = _guard(lambda: run_scenario(cfg, out))
    table = Table(title=f"{cfg.name} (seed {cfg.seed}) -> {out}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for name, metric in result.metrics.items():
        table.add_row(name, f"{metric.value:.3f}", metric.unit)
    console.print(table)
    for warning in result.warnings:
        console.print(f"[yellow]MuJoCo warning: {warning}[/yellow]")


@app.command("imu-calibration")
def imu_calibration(
    scenario: ScenarioArg,
    seconds: Annotated[
        float, typer.Option(help="Time held still in each position.", min=1.0)
    ] = 10.0,
    seed: SeedOption = None,
) -> None:
    """Six-position static calibration of the scenario's IMU, scored against its true errors."""
    from orchard_sim.sensors.imu_calibration import six_position_calibration

    cfg = _guard(lambda: load_scenario(scenario, seed=seed))
    result = six_position_calibration(cfg.sensors.imu, seconds, seed=cfg.seed)
    table = Table(title=f"six-position calibration, IMU unit {cfg.sensors.imu.unit_seed}")
    for column in ("axis", "scale true", "scale est.", "offset true m/s^2", "offset est. m/s^2"):
        table.add_column(column, justify="right")
    for axis, name in enumerate("xyz"):
        table.add_row(
            name,
            f"{result.scale_true[axis]:.5f}",
            f"{result.scale_estimated[axis]:.5f}",
            f"{result.offset_true_mps2[axis]:+.4f}",
            f"{result.offset_estimated_mps2[axis]:+.4f}",
        )
    console.print(table)


def main() -> None:
    """Entry point for ``python -m orchard_sim``."""
    app()
