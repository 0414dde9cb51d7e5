"""Scenario sweeps: a base scenario, a grid or list of overrides, runs in parallel.

A sweep file::

    base: ../demo.yaml             # relative to the sweep file
    grid:                          # every combination (a full factorial)
      robot.speed_mps: [0.5, 1.0, 1.5]
      seed: [0, 1, 2, 3, 4]
    runs:                          # optional: a list of override sets, crossed with the grid
      - {nav.localizer: gnss_ins_ekf}
      - {nav.localizer: oracle}
    timeout_s: 900                 # per run

Every override path and value is validated (the scenario of every run is built) before
anything runs. Each run writes ``runs/<id>/`` atomically (see :mod:`orchard_sim.harness.run`);
``--resume`` skips runs whose folder is complete and holds the same resolved scenario (its
``config.yaml``); a finished run of another scenario (the sweep or its base changed since)
is run again. A run that raises, crashes its process or
times out is recorded with its error and does not stop the others. The table of all runs is
``results.csv`` (and ``results.parquet`` where pyarrow is installed), with one row per run:
its id, status, error, every override, every metric; ``aggregate.csv`` has mean, SD, min and
max of each metric over the seeds of each grid point; ``sweep.json`` names the override paths.
"""

from __future__ import annotations

import csv
import itertools
import json
import multiprocessing as mp
import os
import queue
import re
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nav_stack.atomic_io import atomic_file
from orchard_sim.config import Scenario, ScenarioError, read_scenario_data, read_yaml_file
from orchard_sim.harness.overrides import apply_overrides
from orchard_sim.harness.run import run_scenario
from orchard_sim.sensors.embree_scene import THREADS_ENV

STATUS_OK, STATUS_FAILED, STATUS_TIMEOUT, STATUS_RESUMED = "ok", "failed", "timeout", "resumed"
SWEEP_KEYS = {"base", "grid", "runs", "timeout_s", "name"}


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its id, its overrides and the resolved scenario (as a mapping)."""

    run_id: str
    overrides: dict[str, Any]
    scenario: dict[str, Any]


@dataclass
class RunOutcome:
    """What became of a run."""

    run_id: str
    status: str
    error: str = ""
    metrics: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: its runs in a fixed order, the override paths, the timeout."""

    name: str
    runs: tuple[RunSpec, ...]
    paths: tuple[str, ...]
    timeout_s: float


RUN_LABEL_MAX_CHARS = 100
"""A run's folder name is its index and a label of its overrides cut to this length (the
index keeps names unique): a gate that sets a dozen fields made names past the 255 bytes a
file name may have ("File name too long"), and every run of it failed."""


def _slug(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text).strip("_")[:40] or "x"


def load_sweep(path: str | Path) -> Sweep:
    """Read a sweep file and build (validate) the scenario of every run.

    Raises:
        ScenarioError: One line naming the sweep file and what is wrong: an unknown key, a
            grid that is not lists, an override path that is not a field, a value the
            scenario refuses.
    """
    path = Path(path)
    return sweep_from_mapping(read_yaml_file(path, "sweep"), path)


def sweep_from_mapping(spec: Any, path: Path) -> Sweep:
    """Validate a sweep given as a mapping; ``path`` names it in errors and anchors ``base``.

    Raises:
        ScenarioError: As :func:`load_sweep`.
    """
    if not isinstance(spec, dict):
        raise ScenarioError(f"{path}: a sweep must be a YAML mapping")
    unknown = sorted(set(spec) - SWEEP_KEYS)
    if unknown:
        raise ScenarioError(f"{path}: {unknown[0]}: unknown key (keys: {sorted(SWEEP_KEYS)})")
    if "base" not in spec or not isinstance(spec["base"], str):
        raise ScenarioError(f"{path}: base: missing (the scenario file the runs start from)")
    base_path = Path(spec["base"])
    base_path = base_path if base_path.is_absolute() else path.parent / base_path
    base = read_scenario_data(base_path)
    grid = spec.get("grid") or {}
    runs = spec.get("runs") or [{}]
    if not isinstance(grid, dict) or not all(isinstance(v, list) and v for v in grid.values()):
        raise ScenarioError(f"{path}: grid: must map each override path to a non-empty list")
    if not isinstance(runs, list) or not all(isinstance(r, dict) for r in runs):
        raise ScenarioError(f"{path}: runs: must be a list of mappings of overrides")
    timeout = spec.get("timeout_s", 3600.0)
    if not isinstance(timeout, int | float) or timeout <= 0:
        raise ScenarioError(f"{path}: timeout_s = {timeout!r}: must be a positive number")
    paths: list[str] = []
    for overrides in [*runs, grid]:
        for key in overrides:
            if key not in paths:
                paths.append(key)
    specs: list[RunSpec] = []
    combos = list(itertools.product(*grid.values())) if grid else [()]
    for run in runs:
        for combo in combos:
            overrides = {**run, **dict(zip(grid.keys(), combo, strict=True))}
            try:
                scenario = apply_overrides(base, overrides, source=str(base_path))
            except ScenarioError as error:
                raise ScenarioError(f"{path}: {error}") from None
            label = "-".join(f"{k.split('.')[-1]}={_slug(v)}" for k, v in overrides.items())
            label = label[:RUN_LABEL_MAX_CHARS].rstrip("-_")
            run_id = f"{len(specs):03d}" + (f"-{label}" if label else "")
            specs.append(RunSpec(run_id, overrides, scenario.model_dump(mode="json")))
    return Sweep(str(spec.get("name", path.stem)), tuple(specs), tuple(paths), float(timeout))


# ---------------------------------------------------------------------------------------------
# Executing one run (in a worker process or a Ray task)
# ---------------------------------------------------------------------------------------------


def execute_run(run_dir: str, scenario: dict[str, Any]) -> dict[str, float]:
    """Run one scenario into ``run_dir`` and return its metric values."""
    result = run_scenario(Scenario.model_validate(scenario), run_dir)
    return {name: float(m.value) for name, m in result.metrics.items()}


def _timed_out(run_id: str, timeout_s: float, wall_s: float) -> RunOutcome:
    return RunOutcome(run_id, STATUS_TIMEOUT, f"timed out after {timeout_s:g} s", wall_s=wall_s)


def _failed(run_id: str, error: BaseException, wall_s: float) -> RunOutcome:
    message = f"{type(error).__name__}: {error}".replace("\n", " ")[:500]
    return RunOutcome(run_id, STATUS_FAILED, message, {}, wall_s)


def _child(results: Any, run_id: str, run_dir: str, scenario: dict[str, Any], threads: int) -> None:
    start = time.perf_counter()
    # The cores are shared among the workers (more threads than cores only add switching).
    os.environ.setdefault(THREADS_ENV, str(threads))
    try:
        metrics = execute_run(run_dir, scenario)
        results.put(RunOutcome(run_id, STATUS_OK, "", metrics, time.perf_counter() - start))
    except KeyboardInterrupt:
        return
    except BaseException as error:  # Recorded, not raised: one run must not stop the others.
        results.put(_failed(run_id, error, time.perf_counter() - start))


def completed_metrics(run_dir: Path) -> dict[str, float] | None:
    """The metrics of a finished run folder, or None if it is not complete."""
    try:
        payload = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    return {name: float(entry["value"]) for name, entry in payload.items()}


def holds_scenario(run_dir: Path, scenario: dict[str, Any]) -> bool:
    """Whether a finished run folder was run with this resolved scenario (its config.yaml)."""
    try:
        stored = yaml.safe_load((run_dir / "config.yaml").read_text())
        wanted = Scenario.model_validate(scenario).model_dump(mode="json")
    except (OSError, ValueError, yaml.YAMLError):
        return False
    return bool(stored == wanted)


class LocalExecutor:
    """Runs in worker processes on this machine (``spawn``: each a fresh interpreter).

    The workers share the cores: each run's ray casting uses ``cores // workers`` threads.
    """

    def __init__(self, workers: int, threads_per_run: int | None = None) -> None:
        self.workers = max(1, workers)
        self.threads_per_run = threads_per_run or max(1, (os.cpu_count() or 1) // self.workers)
        """Threads each run's ray casting uses (default: the cores shared by the workers)."""

    def run(
        self,
        specs: list[RunSpec],
        out_dir: Path,
        timeout_s: float,
        on_done: Callable[[RunOutcome], None],
    ) -> None:
        """Run ``specs``; ``on_done`` is called as each one ends."""
        ctx = mp.get_context("spawn")
        results = ctx.Queue()
        pending = list(specs)
        running: dict[str, tuple[Any, float]] = {}
        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    spec = pending.pop(0)
                    proc = ctx.Process(
                        target=_child,
                        args=(
                            results,
                            spec.run_id,
                            str(out_dir / spec.run_id),
                            spec.scenario,
                            self.threads_per_run,
                        ),
                        daemon=True,
                    )
                    proc.start()
                    running[spec.run_id] = (proc, time.monotonic())
                try:
                    outcome = results.get(timeout=0.2)
                    proc, _ = running.pop(outcome.run_id)
                    proc.join()
                    on_done(outcome)
                except queue.Empty:
                    pass
                now = time.monotonic()
                for run_id, (proc, started) in list(running.items()):
                    if now - started > timeout_s:
                        proc.kill()
                        proc.join()
                        running.pop(run_id)
                        on_done(_timed_out(run_id, timeout_s, now - started))
                    elif not proc.is_alive() and proc.exitcode not in (None, 0):
                        # Died without a word (a segfault, the OOM killer): give any result
                        # already queued a moment to arrive first.
                        try:
                            outcome = results.get(timeout=0.5)
                            running.pop(outcome.run_id)[0].join()
                            on_done(outcome)
                            continue
                        except queue.Empty:
                            pass
                        running.pop(run_id)
                        on_done(
                            RunOutcome(
                                run_id,
                                STATUS_FAILED,
                                f"process exited with code {proc.exitcode}",
                                wall_s=now - started,
                            )
                        )
        finally:
            for proc, _ in running.values():
                proc.kill()
                proc.join()


class RayExecutor:
    """Runs as Ray tasks (``ray.init(address=...)``, or a local Ray when no address is given).

    The workers write their run folders themselves, so on a cluster ``out_dir`` must be on a
    file system every node sees.
    """

    def __init__(self, address: str | None, workers: int | None) -> None:
        self.address = address
        self.workers = workers

    def run(
        self,
        specs: list[RunSpec],
        out_dir: Path,
        timeout_s: float,
        on_done: Callable[[RunOutcome], None],
    ) -> None:
        """Run ``specs`` on Ray; ``on_done`` is called as each one ends."""
        try:
            import ray
        except ImportError:
            raise ScenarioError(
                "--executor ray: Ray is not installed (pip install 'orchard-sim[ray]')"
            ) from None
        started_here = not ray.is_initialized()
        if started_here:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address:
                kwargs["address"] = self.address
            elif self.workers:
                kwargs["num_cpus"] = self.workers
            ray.init(**kwargs)
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        # As many tasks in flight as Ray has CPUs, so that a run's time is counted from when
        # it starts, not from when it was queued.
        slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        pending = list(specs)
        running: dict[Any, tuple[str, float]] = {}
        try:
            while pending or running:
                while pending and len(running) < slots:
                    spec = pending.pop(0)
                    ref = task.remote(spec.run_id, str(out_dir / spec.run_id), spec.scenario)
                    running[ref] = (spec.run_id, time.monotonic())
                done, _ = ray.wait(list(running), num_returns=1, timeout=0.2)
                for ref in done:
                    run_id, _started = running.pop(ref)
                    try:
                        on_done(ray.get(ref))
                    except Exception as error:  # the worker itself died
                        on_done(RunOutcome(run_id, STATUS_FAILED, str(error).splitlines()[0]))
                now = time.monotonic()
                for ref, (run_id, started) in list(running.items()):
                    if now - started > timeout_s:
                        ray.cancel(ref, force=True)  # kills the worker process
                        running.pop(ref)
                        on_done(_timed_out(run_id, timeout_s, now - started))
        finally:
            for ref in running:
                ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()


def _ray_task(run_id: str, run_dir: str, scenario: dict[str, Any]) -> RunOutcome:
    """A Ray task: the run in the worker itself (its imports kept from run to run).

    A timeout is the driver's: it cancels the task, which kills the worker process. A task
    holds one of Ray's CPUs, so its run traces on one thread. (It used to start a child
    interpreter of its own for each run, for the timeout: 24 % slower than local.)
    """
    start = time.perf_counter()
    os.environ[THREADS_ENV] = "1"
    try:
        metrics = execute_run(run_dir, scenario)
    except Exception as error:  # Recorded, not raised: one run must not stop the others.
        return _failed(run_id, error, time.perf_counter() - start)
    return RunOutcome(run_id, STATUS_OK, "", metrics, time.perf_counter() - start)


# ---------------------------------------------------------------------------------------------
# The sweep
# ---------------------------------------------------------------------------------------------


def run_sweep(
    sweep: Sweep,
    out_dir: str | Path,
    executor: LocalExecutor | RayExecutor,
    resume: bool = False,
    progress: Callable[[RunOutcome, int, int], None] | None = None,
    stale: list[str] | None = None,
) -> list[RunOutcome]:
    """Run a sweep and write its tables (also when interrupted: the finished runs are kept).

    Args:
        sweep: From :func:`load_sweep`.
        out_dir: The sweep's folder (``runs/``, ``results.csv``, ``aggregate.csv``).
        executor: Where the runs execute.
        resume: Skip runs whose folder is complete and of the same resolved scenario.
        progress: Called with each outcome, the number ended and the total.
        stale: When resuming, the ids of finished runs of another scenario (run again) are
            appended to it.

    Returns:
        The outcome of every run, in the sweep's order (runs not reached are absent).
    """
    out = Path(out_dir)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    outcomes: dict[str, RunOutcome] = {}
    todo = []
    for spec in sweep.runs:
        done = completed_metrics(out / "runs" / spec.run_id) if resume else None
        if done is not None and not holds_scenario(out / "runs" / spec.run_id, spec.scenario):
            done = None
            if stale is not None:
                stale.append(spec.run_id)
        if done is not None:
            outcomes[spec.run_id] = RunOutcome(spec.run_id, STATUS_RESUMED, "", done)
        else:
            todo.append(spec)
    total = len(sweep.runs)

    def on_done(outcome: RunOutcome) -> None:
        outcomes[outcome.run_id] = outcome
        if progress is not None:
            progress(outcome, len(outcomes), total)

    if progress is not None:
        for count, outcome in enumerate(list(outcomes.values()), start=1):
            progress(outcome, count, total)
    try:
        executor.run(todo, out / "runs", sweep.timeout_s, on_done)
    finally:
        ordered = [outcomes[s.run_id] for s in sweep.runs if s.run_id in outcomes]
        write_tables(sweep, ordered, out)
    return ordered


def _table_rows(
    sweep: Sweep, outcomes: Iterable[RunOutcome]
) -> tuple[list[str], list[str], list[dict[str, Any]]]:
    specs = {s.run_id: s for s in sweep.runs}
    metric_names: list[str] = []
    for outcome in outcomes:
        for name in outcome.metrics:
            if name not in metric_names:
                metric_names.append(name)
    columns = [
        "run_id",
        "status",
        "error",
        *sweep.paths,
        *(["seed"] if "seed" not in sweep.paths else []),
        *metric_names,
    ]
    rows = []
    for outcome in outcomes:
        spec = specs[outcome.run_id]
        row: dict[str, Any] = {
            "run_id": outcome.run_id,
            "status": outcome.status,
            "error": outcome.error,
        }
        for path in sweep.paths:
            value = spec.overrides.get(path, "")
            row[path] = json.dumps(value) if isinstance(value, list | dict) else value
        row["seed"] = spec.scenario["seed"]
        for name in metric_names:
            row[name] = outcome.metrics.get(name, float("nan"))
        rows.append(row)
    return columns, metric_names, rows


def write_tables(sweep: Sweep, outcomes: list[RunOutcome], out: Path) -> None:
    """Write ``results.csv`` (+ ``.parquet``) and ``aggregate.csv`` atomically."""
    columns, metric_names, rows = _table_rows(sweep, outcomes)
    _write_csv(out / "results.csv", columns, rows)
    with atomic_file(out / "sweep.json") as tmp:
        tmp.write_text(json.dumps({"name": sweep.name, "override_paths": list(sweep.paths)}) + "\n")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        pass
    else:
        # Override columns can mix types across runs (a value here, absent there): Parquet
        # wants one type per column, so they are stored as text (null where absent).
        overrides = set(sweep.paths) - {"seed"}

        def cell(key: str, value: Any) -> Any:
            if key in overrides:
                return None if value == "" else str(value)
            return value

        records = [{k: cell(k, r.get(k)) for k in columns} for r in rows]
        table = pa.Table.from_pylist(records) if rows else None
        if table is not None:
            with atomic_file(out / "results.parquet") as tmp:
                pq.write_table(table, tmp)
    group_paths = [p for p in sweep.paths if p != "seed"]
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[p] for p in group_paths), []).append(row)
    agg_columns = [*group_paths, "runs", "ok"]
    for name in metric_names:
        agg_columns += [f"{name}_mean", f"{name}_sd", f"{name}_min", f"{name}_max"]
    agg_rows = []
    for key, members in groups.items():
        ok = [m for m in members if m["status"] in (STATUS_OK, STATUS_RESUMED)]
        row = dict(zip(group_paths, key, strict=True))
        row["runs"], row["ok"] = len(members), len(ok)
        for name in metric_names:
            values = np.array([m[name] for m in ok], dtype=float)
            values = values[np.isfinite(values)]
            stats = (
                (
                    values.mean(),
                    values.std(ddof=1) if len(values) > 1 else 0.0,
                    values.min(),
                    values.max(),
                )
                if len(values)
                else (float("nan"),) * 4
            )
            for suffix, value in zip(("mean", "sd", "min", "max"), stats, strict=True):
                row[f"{name}_{suffix}"] = float(value)
        agg_rows.append(row)
    _write_csv(out / "aggregate.csv", agg_columns, agg_rows)


def _write_csv(path: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    with atomic_file(path) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in row.items()}
            )


def read_results(out_dir: str | Path) -> list[dict[str, str]]:
    """The rows of a sweep's ``results.csv`` (strings, as written)."""
    with (Path(out_dir) / "results.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


def default_workers() -> int:
    """One worker per core."""
    return os.cpu_count() or 1


def is_terminal() -> bool:
    """Whether standard output is a terminal (progress bars only then)."""
    return sys.stdout.isatty()
