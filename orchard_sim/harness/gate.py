"""Accuracy gates for CI: run scenarios over seeds, compare metrics with bounds, report JUnit.

A gate file::

    name: gnss_ins_ekf_open_sky
    scenario: ekf_open_sky.yaml        # relative to the gate file; or `sweep: a_sweep.yaml`
    seeds: [0, 1, 2]                   # with `scenario`: the runs
    set: {nav.localizer: gnss_ins_ekf} # optional overrides
    timeout_s: 600                     # per run
    criteria:
      - {metric: loc_lateral_mean, op: "<", bound: 0.03, over: mean}
      - {metric: completion, op: ">=", bound: 1.0, over: each}

``over`` says how the runs (the seeds) are combined before the comparison: ``mean``,
``median``, ``max``, ``min``, or ``each`` (every run must pass on its own). For a sweep, each
criterion is checked at every grid point (over that point's seeds). A failed or timed-out run
fails the criteria of its grid point. Each criterion at each point is one JUnit test case.
"""

from __future__ import annotations

import math
import operator
import re
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nav_stack.atomic_io import atomic_file
from orchard_sim.config import ScenarioError, read_yaml_file
from orchard_sim.harness.sweep import (
    STATUS_OK,
    STATUS_RESUMED,
    LocalExecutor,
    RunOutcome,
    Sweep,
    load_sweep,
    run_sweep,
    sweep_from_mapping,
)
from orchard_sim.scoring import is_metric_name

OPS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge, "==": operator.eq}
OVER: dict[str, Any] = {
    "mean": np.mean,
    "median": np.median,
    "max": np.max,
    "min": np.min,
}
GATE_KEYS = {"name", "scenario", "sweep", "seeds", "set", "timeout_s", "criteria"}


class GateError(ScenarioError):
    """A gate file that cannot be used; one line naming file, field and value."""


@dataclass(frozen=True)
class Criterion:
    """``metric op bound``, combining the runs by ``over``."""

    metric: str
    op: str
    bound: float
    over: str

    def describe(self) -> str:
        """E.g. ``loc_lateral_mean < 0.03 (mean over seeds)``."""
        return f"{self.metric} {self.op} {self.bound:g} ({self.over} over seeds)"


@dataclass(frozen=True)
class Gate:
    """A gate: its runs as a sweep, and its criteria."""

    name: str
    source: Path
    sweep: Sweep
    criteria: tuple[Criterion, ...]

    @property
    def folder_name(self) -> str:
        """The gate's name as a safe file name (its runs' folder under ``--out``).

        Anything but letters, digits, ``.``, ``_`` and ``-`` becomes ``_``, and leading
        dots go, so a name such as ``../../x`` stays inside ``--out``.
        """
        safe = re.sub(r"[^A-Za-z0-9._-]+", "_", self.name).lstrip(".")
        return safe[:100] or "gate"


@dataclass(frozen=True)
class CaseResult:
    """One criterion at one grid point.

    Attributes:
        gate: The gate's name.
        point: The grid point's overrides (``all`` for a gate over seeds alone).
        criterion: What was checked.
        actual: The runs' value the bound was compared with (NaN if none).
        passed: Whether the criterion holds.
        message: One line saying why.
        seconds: The point's share of run time: its runs' wall time over its criteria.
        errored: The point's runs did not all finish (crashed or timed out): the criterion
            could not be checked (a JUnit ``<error>``, not a ``<failure>``).
    """

    gate: str
    point: str
    criterion: Criterion
    actual: float
    passed: bool
    message: str
    seconds: float
    errored: bool = False


def load_gate(path: str | Path) -> Gate:
    """Read and validate a gate file (and the scenarios of all its runs).

    Raises:
        GateError: Naming the file and the field.
    """
    path = Path(path)
    try:
        spec = read_yaml_file(path, "gate")
    except ScenarioError as error:
        raise GateError(str(error)) from None
    if not isinstance(spec, dict):
        raise GateError(f"{path}: a gate must be a YAML mapping")
    unknown = sorted(set(spec) - GATE_KEYS)
    if unknown:
        raise GateError(f"{path}: {unknown[0]}: unknown key (keys: {sorted(GATE_KEYS)})")
    if ("scenario" in spec) == ("sweep" in spec):
        raise GateError(f"{path}: give exactly one of scenario or sweep")
    name = str(spec.get("name", path.stem))
    if "sweep" in spec:
        sweep_path = path.parent / str(spec["sweep"])
        try:
            sweep = load_sweep(sweep_path)
        except ScenarioError as error:
            raise GateError(f"{path}: sweep: {error}") from None
    else:
        seeds = spec.get("seeds", [0])
        if (
            not isinstance(seeds, list)
            or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)
        ):
            raise GateError(f"{path}: seeds = {seeds!r}: must be a list of integers")
        overrides = spec.get("set") or {}
        if not isinstance(overrides, dict):
            raise GateError(f"{path}: set: must map override paths to values")
        synthetic = {
            "base": str((path.parent / str(spec["scenario"])).resolve()),
            "grid": {**{k: [v] for k, v in overrides.items()}, "seed": seeds},
            "timeout_s": spec.get("timeout_s", 3600.0),
            "name": name,
        }
        try:
            sweep = sweep_from_mapping(synthetic, path)
        except ScenarioError as error:
            text = str(error)
            raise GateError(text if text.startswith(f"{path}:") else f"{path}: {text}") from None
    criteria = []
    raw = spec.get("criteria")
    if not isinstance(raw, list) or not raw:
        raise GateError(f"{path}: criteria: must be a non-empty list")
    for i, entry in enumerate(raw):
        where = f"{path}: criteria[{i}]"
        if not isinstance(entry, dict):
            raise GateError(f"{where}: must be a mapping with metric, op, bound")
        extra = sorted(set(entry) - {"metric", "op", "bound", "over"})
        if extra:
            raise GateError(f"{where}.{extra[0]}: unknown key")
        metric = entry.get("metric")
        if not isinstance(metric, str) or not is_metric_name(metric):
            raise GateError(f"{where}.metric = {metric!r}: not a metric a run reports")
        op = entry.get("op")
        if op not in OPS:
            raise GateError(f"{where}.op = {op!r}: must be one of {sorted(OPS)}")
        bound = entry.get("bound")
        if not isinstance(bound, int | float) or isinstance(bound, bool):
            raise GateError(f"{where}.bound = {bound!r}: must be a number")
        if not math.isfinite(bound):
            raise GateError(f"{where}.bound = {bound!r}: must be finite")
        over = entry.get("over", "mean")
        if over not in (*OVER, "each"):
            raise GateError(f"{where}.over = {over!r}: must be one of {[*OVER, 'each']}")
        criteria.append(Criterion(metric, op, float(bound), over))
    return Gate(name, path, sweep, tuple(criteria))


def gate_files(paths: list[Path]) -> list[Path]:
    """Gate files named directly, and every ``*.yaml`` in folders named (sorted).

    Raises:
        GateError: For a path that does not exist or a folder without gates.
    """
    out = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("*.yaml"))
            if not found:
                raise GateError(f"{path}: no gate files (*.yaml) in this folder")
            out += found
        elif path.is_file():
            out.append(path)
        else:
            raise GateError(f"{path}: no such file or folder")
    return out


def evaluate(gate: Gate, outcomes: list[RunOutcome]) -> list[CaseResult]:
    """Check every criterion at every grid point of the gate's runs."""
    specs = {s.run_id: s for s in gate.sweep.runs}
    points: dict[str, list[RunOutcome]] = {}
    for outcome in outcomes:
        overrides = {k: v for k, v in specs[outcome.run_id].overrides.items() if k != "seed"}
        label = ", ".join(f"{k}={v}" for k, v in overrides.items()) or "all"
        points.setdefault(label, []).append(outcome)
    results = []
    for label, members in points.items():
        bad = [m for m in members if m.status not in (STATUS_OK, STATUS_RESUMED)]
        # Every criterion at a point shares its runs: each gets an equal share of their time,
        # so the cases' times add up to the runs'.
        seconds = sum(m.wall_s for m in members) / len(gate.criteria)
        for criterion in gate.criteria:
            if bad:
                message = f"{len(bad)} of {len(members)} runs did not finish: {bad[0].error}"
                results.append(
                    CaseResult(gate.name, label, criterion, math.nan, False, message, seconds, True)
                )
                continue
            values = np.array([m.metrics.get(criterion.metric, math.nan) for m in members])
            compare = OPS[criterion.op]
            if np.isnan(values).any():
                actual, passed = math.nan, False
                message = f"{criterion.metric} missing or NaN in {int(np.isnan(values).sum())} runs"
            elif criterion.over == "each":
                failing = [v for v in values if not compare(v, criterion.bound)]
                # The worst run: the largest for an upper bound, the smallest for a lower one.
                if criterion.op in ("<", "<="):
                    actual = float(values.max())
                elif criterion.op in (">", ">="):
                    actual = float(values.min())
                else:
                    actual = float(values[np.argmax(np.abs(values - criterion.bound))])
                passed = not failing
                message = (
                    f"{len(failing)} of {len(values)} runs fail; worst {actual:.4g}, "
                    f"expected {criterion.op} {criterion.bound:g}"
                    if failing
                    else f"all {len(values)} runs pass; worst {actual:.4g}"
                )
            else:
                actual = float(OVER[criterion.over](values))
                passed = bool(compare(actual, criterion.bound))
                margin = actual - criterion.bound
                message = f"actual {actual:.4g}, expected {criterion.op} {criterion.bound:g}"
                if not passed:
                    message += f" (off by {abs(margin):.3g})"
            results.append(
                CaseResult(gate.name, label, criterion, actual, passed, message, seconds)
            )
    return results


def run_gates(paths: list[Path], out_dir: Path, workers: int) -> list[GateResult]:
    """Load every gate (all validated before any runs), run them, evaluate them."""
    gates = [load_gate(p) for p in gate_files(paths)]
    results = []
    for gate in gates:
        start = time.perf_counter()
        outcomes = run_sweep(gate.sweep, out_dir / gate.folder_name, LocalExecutor(workers))
        results.append(GateResult(gate, evaluate(gate, outcomes), time.perf_counter() - start))
    return results


@dataclass(frozen=True)
class GateResult:
    """A gate's cases and how long its runs took, start to end."""

    gate: Gate
    cases: list[CaseResult]
    seconds: float


def junit_name(text: str) -> str:
    """A JUnit class-name part: letters, digits, ``_``, ``-`` and ``=`` kept, the rest ``_``.

    Tools read dots in a ``classname`` as package separators, and spaces and commas break
    their links: a grid point ``nav.localizer=ndt, seed=0`` becomes ``nav_localizer=ndt_seed=0``.
    """
    return re.sub(r"[^A-Za-z0-9_=-]+", "_", text).strip("_") or "_"


def write_junit(results: list[GateResult], path: Path) -> None:
    """JUnit XML (the Jenkins xUnit ``junit-10.xsd``): a ``<testsuite>`` per gate.

    One ``<testcase>`` per criterion and grid point, ``classname`` ``GATE.POINT`` (one dot:
    package and class); a criterion that does not hold is a ``<failure>``, one whose runs
    did not finish an ``<error>``. A suite's ``time`` is the gate's wall time; a case's is
    its point's run time shared among the point's criteria.
    """
    root = ET.Element("testsuites", name="orchard-sim gates")
    all_cases = [c for r in results for c in r.cases]
    for result in results:
        cases = result.cases
        suite = ET.SubElement(
            root,
            "testsuite",
            name=result.gate.name,
            tests=str(len(cases)),
            failures=str(sum(not c.passed and not c.errored for c in cases)),
            errors=str(sum(c.errored for c in cases)),
            skipped="0",
            time=f"{result.seconds:.3f}",
            file=str(result.gate.source),
        )
        for c in cases:
            case = ET.SubElement(
                suite,
                "testcase",
                classname=f"{junit_name(c.gate)}.{junit_name(c.point)}",
                name=c.criterion.describe(),
                time=f"{c.seconds:.3f}",
            )
            if c.errored:
                ET.SubElement(
                    case, "error", message=c.message, type="RunError"
                ).text = f"{c.criterion.describe()} could not be checked: {c.message}"
            elif not c.passed:
                ET.SubElement(
                    case, "failure", message=c.message, type="CriterionFailed"
                ).text = f"expected {c.criterion.describe()}, actual {c.actual:.6g}"
            ET.SubElement(case, "system-out").text = c.message
    root.set("tests", str(len(all_cases)))
    root.set("failures", str(sum(not c.passed and not c.errored for c in all_cases)))
    root.set("errors", str(sum(c.errored for c in all_cases)))
    root.set("time", f"{sum(r.seconds for r in results):.3f}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as tmp:
        ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
