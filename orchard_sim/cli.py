"""Command line: ``orchard-sim world`` and ``orchard-sim run``.

Bad input (a scenario or survey that does not validate, an output path that cannot be
written) prints one line naming the file, field and value to stderr and exits with status 2.

Each command imports the harness it runs inside its function: importing all of them (the
simulator, the sweep and report machinery, matplotlib) takes seconds that ``--help`` and a
refused input do not need (``benchmarks/bench_startup.py`` measures it). No import cycle is
dodged this way; the test of the import graph allows function-level imports in this module
only.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from orchard_sim.config import ScenarioError, load_scenario

if TYPE_CHECKING:
    from orchard_sim.viz.recorder import NullRecorder

try:  # Typer 0.2x runs a vendored Click; its exceptions are those, not click's
    from typer._click import exceptions as click_errors
except ImportError:  # pragma: no cover - a Typer on the real Click
    from click import exceptions as click_errors  # type: ignore[no-redef]

app = typer.Typer(
    help="MuJoCo digital twin of a Y-trellis pear orchard with an AgileX Scout 2.0.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console() if sys.stdout.isatty() else Console(width=160)

T = TypeVar("T")

ScenarioArg = Annotated[Path, typer.Argument(help="Scenario YAML file.", show_default=False)]
SeedOption = Annotated[
    int | None, typer.Option("--seed", help="Replace the scenario's seed.", min=0)
]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override a scenario field by dotted path, e.g. --set robot.speed_mps=1.5 "
        "(repeatable; values are YAML).",
    ),
]


def _overrides(assignments: list[str] | None) -> dict[str, object]:
    from orchard_sim.harness.overrides import check_path, parse_assignment

    out: dict[str, object] = {}
    for text in assignments or []:
        try:
            path, value = parse_assignment(text)
            check_path(path)
        except ScenarioError as error:
            _fail(str(error))
        out[path] = value
    return out


def _fail(message: str) -> None:
    """Print one line to stderr and exit with status 2."""
    print(f"orchard-sim: error: {message}", file=sys.stderr)
    raise typer.Exit(code=2)


def _guard(action: Callable[[], T], source: Path | None = None) -> T:
    """Run ``action``, turning input errors into a one-line message and exit status 2.

    ``source``: the scenario file an error found after loading it is about (named first in
    the message unless the message already does).
    """
    try:
        return action()
    except ScenarioError as error:  # a SurveyError is one too
        message = str(error)
        if source is not None and not message.startswith(str(source)):
            message = f"{source}: {message}"
        _fail(message)
    except OSError as error:
        _fail(f"{error.filename}: {error.strerror}")
    raise AssertionError("unreachable")


def _check_writable(path: Path, what: str) -> None:
    """Refuse an output file path whose folder is missing or that names a folder (exit 2)."""
    parent = path.parent if path.parent != Path("") else Path(".")
    if not parent.is_dir():
        _fail(f"{path}: {what}: folder {parent} does not exist")
    if path.is_dir():
        _fail(f"{path}: {what}: is a folder; name a file")


RESULT_MARKERS = {
    "run": ("config.yaml", "metrics.json"),
    "map": ("trellis.pcd", "metadata.json"),
    "bag": ("metadata.yaml",),
    "replay": ("replay.yaml", "metrics.json"),
}
"""Files whose presence marks a folder as an earlier results folder of ours (replaceable)."""


def _print_metrics(title: str, metrics: dict[str, Any], value_format: str) -> None:
    """A table of metrics (name, value in ``value_format``, unit) on the console."""
    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for name, metric in metrics.items():
        table.add_row(name, value_format.format(metric.value), metric.unit)
    console.print(table)


def _check_out_folder(out: Path, kind: str) -> None:
    """Refuse an ``--out`` that would replace what the user owns (exit 2, one line).

    The folder may be new, empty, or an earlier ``kind`` folder of ours; its parent must be
    a writable folder. Checked before the simulation, so nothing runs for nothing.
    """
    if out.exists() and not out.is_dir():
        _fail(f"--out {out}: is a file, not a folder (nothing was written)")
    resolved, here = out.resolve(), Path.cwd().resolve()
    if resolved == here or resolved in here.parents:
        _fail(f"--out {out}: is the current folder or holds it; name a folder for the results")
    if out.is_dir():
        entries = sorted(p.name for p in out.iterdir())
        ours = all((out / name).is_file() for name in RESULT_MARKERS[kind])
        if entries and not ours:
            _fail(
                f"--out {out}: holds files that are not an orchard-sim {kind} folder "
                f"({entries[0]}{', ...' if len(entries) > 1 else ''}); nothing was written: "
                "choose a new or empty folder"
            )
    parent = resolved.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        _fail(f"--out {out}: folder {parent} is not writable")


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
    for path, what in ((export_mjcf, "--export-mjcf"), (export_survey, "--export-survey")):
        if path is not None:
            _check_writable(path, what)
    cfg = _guard(lambda: load_scenario(scenario, seed=seed))
    from orchard_sim.seeding import world_rng
    from orchard_sim.world import make_layout
    from orchard_sim.world.build import build_spec
    from orchard_sim.world.build import export_mjcf as write_mjcf
    from orchard_sim.world.survey import export_survey as write_survey

    layout = _guard(lambda: make_layout(cfg.orchard, world_rng(cfg.seed)), scenario)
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
    out: Annotated[
        Path,
        typer.Option("--out", help="Results folder (new, empty, or an earlier run's: replaced)."),
    ],
    seed: SeedOption = None,
    set_: SetOption = None,
    rerun: Annotated[
        Path | None, typer.Option("--rerun", help="Record the run to this Rerun .rrd file.")
    ] = None,
    rerun_spawn: Annotated[
        bool, typer.Option("--rerun-spawn", help="Open the Rerun viewer and stream to it.")
    ] = False,
    rerun_lidar: Annotated[
        str,
        typer.Option(
            "--rerun-lidar",
            help="LiDAR scans in the recording: every, 1-in-N (default 1-in-20) or off.",
        ),
    ] = "1-in-20",
    rerun_lidar_colour: Annotated[
        str,
        typer.Option(
            "--rerun-lidar-colour",
            help="Colour LiDAR points by what they hit (class, the default) or by the scan's "
            "intensity (the field LiDAR's; the ideal one has none and keeps the class).",
        ),
    ] = "class",
    bag: Annotated[
        Path | None,
        typer.Option(
            "--bag",
            help="Also write the run as a ROS 2 bag: a rosbag2 folder (metadata.yaml and an "
            "MCAP file) that ros2 bag play and rosbags read; topics from the scenario's bag "
            "section.",
        ),
    ] = None,
) -> None:
    """Run a scenario; write config, ground truth, metrics and sensor logs to --out."""
    from orchard_sim.harness.overrides import load_with_overrides

    overrides = _overrides(set_)
    cfg = _guard(lambda: load_with_overrides(scenario, seed=seed, overrides=overrides))
    _check_out_folder(out, "run")
    from orchard_sim.harness.run import run_scenario  # the simulator: after the input checks

    if rerun is not None:
        _check_writable(rerun, "--rerun")
    from orchard_sim.viz.recorder import colour_by_intensity, lidar_every

    for option, value, check in (
        ("--rerun-lidar", rerun_lidar, lidar_every),
        ("--rerun-lidar-colour", rerun_lidar_colour, colour_by_intensity),
    ):
        try:
            check(value)
        except ValueError as error:
            _fail(f"{option} {error}")
    if bag is not None:
        _check_out_folder(bag, "bag")
        inside = bag.resolve()
        if inside == out.resolve() or out.resolve() in inside.parents:
            _fail(f"--bag {bag}: is inside --out {out}, which the run replaces; name another")
    recorder = _make_recorder(rerun, rerun_spawn, cfg.name, rerun_lidar, rerun_lidar_colour)
    if bag is None:
        result = _guard(lambda: run_scenario(cfg, out, recorder=recorder), scenario)
    else:
        from orchard_sim.bag.writer import BagRecorder
        from orchard_sim.viz.recorder import RecorderGroup

        with BagRecorder(bag, cfg.bag) as bag_recorder:
            both = RecorderGroup([r for r in (recorder, bag_recorder) if r is not None])
            result = _guard(lambda: run_scenario(cfg, out, recorder=both), scenario)
        console.print(
            f"wrote the ROS 2 bag {escape(str(bag))} ({sum(bag_recorder.messages.values())} "
            f"messages on {len(bag_recorder.messages)} topics)"
        )
    _print_metrics(f"{cfg.name} (seed {cfg.seed}) -> {out}", result.metrics, "{:.3f}")
    for note in result.notes:
        console.print(escape(note))
    for warning in result.warnings:
        console.print(f"[yellow]MuJoCo warning: {warning}[/yellow]")


@app.command("map")
def map_(
    scenario: ScenarioArg,
    out: Annotated[
        Path, typer.Option("--out", help="Map folder (new, empty, or an earlier map's: replaced).")
    ],
    seed: SeedOption = None,
    set_: SetOption = None,
    method: Annotated[
        str,
        typer.Option(
            "--method",
            help="ndt (scan-to-map NDT, georeferenced to RTK) or a pose graph: lio_sam, "
            "lio_sam_gnss, april_lio_sam, april_lio_sam_gnss. Several, comma-separated: "
            "one drive, a map folder per method in --out.",
        ),
    ] = "ndt",
) -> None:
    """Drive the scenario's route and build a map; write raw.pcd, trellis.pcd, metrics."""
    from orchard_sim.harness.overrides import load_with_overrides
    from orchard_sim.harness.prior_map import MAPPING_METHODS, build_maps

    methods = [m.strip() for m in method.split(",")]
    for name in methods:
        if name not in MAPPING_METHODS:
            _fail(f"--method = {name!r}: not one of {', '.join(MAPPING_METHODS)}")
    if len(set(methods)) != len(methods):
        _fail(f"--method = {method!r}: names a method twice")
    overrides = _overrides(set_)
    cfg = _guard(lambda: load_with_overrides(scenario, seed=seed, overrides=overrides))
    if len(methods) == 1:
        out_dirs = {methods[0]: out}
    else:
        if out.exists() and not out.is_dir():
            _fail(f"--out {out}: is a file, not a folder (nothing was written)")
        out_dirs = {name: out / name for name in methods}
    for folder in out_dirs.values():
        _check_out_folder(folder, "map")
    results = _guard(lambda: build_maps(cfg, out_dirs), scenario)
    for name, result in results.items():
        title = f"map of {cfg.name} (seed {cfg.seed}, {name}) -> {result.folder}"
        _print_metrics(title, result.metrics, "{:.4g}")


def _make_recorder(
    path: Path | None,
    spawn: bool,
    name: str,
    lidar: str = "1-in-20",
    lidar_colour: str = "class",
) -> NullRecorder | None:
    if path is None and not spawn:
        return None
    from orchard_sim.viz.recorder import RerunRecorder

    return RerunRecorder(name, path=path, spawn=spawn, lidar=lidar, lidar_colour=lidar_colour)


@app.command()
def replay(
    bag: Annotated[
        Path,
        typer.Argument(
            help="A rosbag2 folder (MCAP or sqlite3) or an .mcap file.", show_default=False
        ),
    ],
    out: Annotated[
        Path,
        typer.Option("--out", help="Results folder (new, empty, or an earlier replay's)."),
    ],
    nav: Annotated[
        str, typer.Option("--nav", help="A registered localizer, e.g. gnss_ins_ekf or ndt.")
    ] = "gnss_ins_ekf",
    param: Annotated[
        list[str] | None,
        typer.Option("--param", help="A localizer parameter, NAME=VALUE (YAML; repeatable)."),
    ] = None,
    map_path: Annotated[
        Path | None,
        typer.Option("--map", help="Prior map (PCD) for a localizer that needs one (ndt)."),
    ] = None,
    robot: Annotated[
        Path | None,
        typer.Option(
            "--robot",
            help="Robot description (YAML: geodetic_origin, magnetic_field_enu_t, wheels, "
            "lidar, ...) for a bag that has none (one not written by orchard-sim).",
        ),
    ] = None,
    topic: Annotated[
        list[str] | None,
        typer.Option(
            "--topic", help="Map a topic, KIND=NAME, e.g. lidar=/velodyne_points (repeatable)."
        ),
    ] = None,
    rate_hz: Annotated[
        float,
        typer.Option("--rate-hz", help="Estimates per second in a bag without /clock.", min=0.1),
    ] = 50.0,
) -> None:
    """Run a localizer on a recorded ROS 2 bag; write estimate.tum and metrics to --out."""
    import yaml
    from pydantic import ValidationError

    from nav_stack import registry
    from orchard_sim.bag.replay import BagError, write_replay
    from orchard_sim.bag.replay import replay as replay_bag
    from orchard_sim.config import BagTopicsConfig

    params: dict[str, Any] = {}
    for text in param or []:
        name, sep, value = text.partition("=")
        if not sep or not name:
            _fail(f"--param {text!r}: expected NAME=VALUE")
        try:
            params[name] = yaml.safe_load(value)
        except yaml.YAMLError:
            _fail(f"--param {text!r}: the value is not YAML")
    if map_path is not None:
        if not map_path.is_file():
            _fail(f"--map {map_path}: no such file")
        params["map_path"] = str(map_path)
    mapping: dict[str, str] = {}
    for text in topic or []:
        kind, sep, name = text.partition("=")
        if not sep:
            kinds = ", ".join(BagTopicsConfig.model_fields)
            _fail(f"--topic {text!r}: expected KIND=NAME (kinds: {kinds})")
        mapping[kind] = name
    try:
        topics = BagTopicsConfig.model_validate(mapping)
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        _fail(f"--topic {where} = {first.get('input')!r}: {first['msg']}")
    _check_out_folder(out, "replay")
    try:
        registry.check_params("localizer", nav, params)
        result = replay_bag(bag, nav, params, topics, robot, rate_hz)
    except (BagError, registry.RegistryError) as error:
        _fail(str(error))
    description = {
        "bag": str(bag),
        "localizer": nav,
        "params": params,
        "topics": topics.model_dump(),
        "robot": str(robot) if robot is not None else "bag metadata",
    }
    _guard(lambda: write_replay(result, out, description))
    _print_metrics(f"{nav} on {bag} -> {out}", result.metrics, "{:.4g}")


@app.command()
def sweep(
    sweep_file: Annotated[Path, typer.Argument(help="Sweep YAML file.", show_default=False)],
    out: Annotated[Path, typer.Option("--out", help="Sweep folder (runs/, results.csv).")],
    workers: Annotated[
        int | None, typer.Option("--workers", help="Parallel runs (default: one per core).", min=1)
    ] = None,
    executor: Annotated[
        str, typer.Option("--executor", help="local (processes here) or ray (a Ray cluster).")
    ] = "local",
    address: Annotated[
        str | None, typer.Option("--address", help="Ray cluster address (ray executor).")
    ] = None,
    resume: Annotated[
        bool,
        typer.Option("--resume", help="Skip runs already finished with the same scenario."),
    ] = False,
) -> None:
    """Run a scenario sweep in parallel; write runs/, results.csv and aggregate.csv.

    Exits 1 when a run failed or timed out (each is recorded in results.csv).
    """
    from orchard_sim.harness import sweep as sweeps

    if executor not in ("local", "ray"):
        _fail(f"--executor {executor!r}: must be local or ray")
    spec = _guard(lambda: sweeps.load_sweep(sweep_file))
    n_workers = workers or sweeps.default_workers()
    runner = (
        sweeps.LocalExecutor(n_workers)
        if executor == "local"
        else sweeps.RayExecutor(address, workers)
    )
    failed = 0

    def report(outcome: sweeps.RunOutcome, done: int, total: int) -> None:
        nonlocal failed
        if outcome.status in (sweeps.STATUS_FAILED, sweeps.STATUS_TIMEOUT):
            failed += 1
            print(f"run {outcome.run_id}: {outcome.status}: {outcome.error}", file=sys.stderr)

    interrupted = False
    stale: list[str] = []
    if sweeps.is_terminal():
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} done, {task.fields[failed]} failed"),
            TimeRemainingColumn(),
            console=console,
        ) as bar:
            task = bar.add_task(spec.name, total=len(spec.runs), failed=0)

            def on_progress(outcome: sweeps.RunOutcome, done: int, total: int) -> None:
                report(outcome, done, total)
                bar.update(task, completed=done, failed=failed)

            try:
                outcomes = _guard(
                    lambda: sweeps.run_sweep(spec, out, runner, resume, on_progress, stale)
                )
            except KeyboardInterrupt:
                interrupted = True
    else:
        try:
            outcomes = _guard(lambda: sweeps.run_sweep(spec, out, runner, resume, report, stale))
        except KeyboardInterrupt:
            interrupted = True
    if interrupted:
        print(f"interrupted: finished runs are kept in {out}", file=sys.stderr)
        raise typer.Exit(code=130)
    ok = sum(o.status in (sweeps.STATUS_OK, sweeps.STATUS_RESUMED) for o in outcomes)
    if stale:
        console.print(
            f"{spec.name}: {len(stale)} finished runs held another scenario and were run again"
        )
    console.print(
        f"{spec.name}: {ok}/{len(spec.runs)} runs ok, {failed} failed -> {out / 'results.csv'}"
    )
    if ok < len(spec.runs):
        raise typer.Exit(code=1)  # a failed or timed-out run fails the command (CI notices)


@app.command()
def gate(
    paths: Annotated[
        list[Path], typer.Argument(help="Gate files, or folders of them.", show_default=False)
    ],
    out: Annotated[Path, typer.Option("--out", help="Where the gates' runs go.")] = Path(
        "results/gates"
    ),
    junit: Annotated[
        Path | None, typer.Option("--junit", help="Write a JUnit XML report here.")
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="Parallel runs (default: one per core).", min=1)
    ] = None,
) -> None:
    """Run accuracy gates; exit 0 if all criteria pass, 1 if any fails, 2 on a bad gate file."""
    from orchard_sim.harness import gate as gates
    from orchard_sim.harness.sweep import default_workers

    try:  # every gate file is validated before anything runs
        for gate_file in gates.gate_files(paths):
            gates.load_gate(gate_file)
    except ScenarioError as error:
        _fail(str(error))
    if junit is not None and junit.is_dir():  # before the runs, not after them
        _fail(f"{junit}: --junit: is a folder; name a file")
    gate_results = _guard(lambda: gates.run_gates(paths, out, workers or default_workers()))
    if junit is not None:
        _guard(lambda: gates.write_junit(gate_results, junit))
    results = [case for g in gate_results for case in g.cases]
    table = Table(title="gates")
    for column in ("gate", "grid point", "criterion", "actual", "status"):
        table.add_column(column)
    for r in results:
        status = (
            "[green]pass[/green]"
            if r.passed
            else "[red]ERROR[/red]"
            if r.errored
            else "[red]FAIL[/red]"
        )
        actual = f"{r.actual:.4g}" if r.actual == r.actual else "-"
        table.add_row(escape(r.gate), escape(r.point), r.criterion.describe(), actual, status)
    console.print(table)
    failed = [r for r in results if not r.passed]
    for r in failed:
        console.print(
            f"[red]FAIL[/red] {escape(f'{r.gate} [{r.point}] {r.criterion.metric}: {r.message}')}"
        )
    console.print(f"{len(results) - len(failed)}/{len(results)} criteria pass")
    raise typer.Exit(code=1 if failed else 0)


@app.command()
def report(
    folder: Annotated[
        Path, typer.Argument(help="A sweep's or a run's results folder.", show_default=False)
    ],
    reference: Annotated[
        Path | None,
        typer.Option("--reference", help="A study's figures (YAML) to put the results beside."),
    ] = None,
) -> None:
    """Write report.md and PNG plots (trajectories, errors, box plots, GNSS) into FOLDER."""
    from orchard_sim.viz.report import write_report

    path = _guard(lambda: write_report(folder, reference))
    console.print(f"wrote {path}")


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
    """Entry point of ``orchard-sim`` and ``python -m orchard_sim``.

    Click's usage errors (a bad option value, an unknown option, a missing argument) come out
    as one line and exit status 2, as every other bad input does, instead of a usage box.
    """
    try:
        code = app(standalone_mode=False)
    except click_errors.NoArgsIsHelpError as error:
        if error.ctx is not None:
            print(error.ctx.get_help())
        raise SystemExit(0) from None
    except click_errors.UsageError as error:
        sub = error.ctx is not None and error.ctx.parent is not None
        where = f"{error.ctx.info_name}: " if sub and error.ctx is not None else ""
        message = " ".join(error.format_message().split())
        print(f"orchard-sim: error: {where}{message}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    raise SystemExit(code if isinstance(code, int) else 0)
