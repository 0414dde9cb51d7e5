"""Sweeps (local and Ray), overrides and CI gates."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from typer.testing import CliRunner

from orchard_sim.cli import app
from orchard_sim.config import ScenarioError
from orchard_sim.harness.gate import (
    CaseResult,
    Criterion,
    GateError,
    GateResult,
    evaluate,
    load_gate,
    write_junit,
)
from orchard_sim.harness.overrides import load_with_overrides
from orchard_sim.harness.sweep import (
    STATUS_OK,
    STATUS_TIMEOUT,
    LocalExecutor,
    RayExecutor,
    RunOutcome,
    load_sweep,
    read_results,
    run_sweep,
)

runner = CliRunner()

BASE = """name: tiny
orchard:
  n_rows: 3
  trees_per_row: 4
route:
  alleys: [0]
sensors:
  lidar: {enabled: false}
sim:
  max_duration_s: 4.0
nav:
  localizer: oracle
"""

WALL_CLOCK = (
    "rtf",
    "localizer_update_p50",
    "localizer_update_p95",
    "local_planner_p50",
    "local_planner_p95",
)


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


@pytest.fixture
def base(tmp_path: Path) -> Path:
    return write(tmp_path, "base.yaml", BASE)


def test_overrides_apply_by_dotted_path_and_bad_paths_are_named(base: Path) -> None:
    scenario = load_with_overrides(
        base, overrides={"robot.speed_mps": 0.5, "nav.localizer": "oracle"}
    )
    assert scenario.robot.speed_mps == 0.5
    scenario = load_with_overrides(base, overrides={"nav.controller_params.lookahead_m": 3.0})
    assert scenario.nav.controller_params == {"lookahead_m": 3.0}
    with pytest.raises(ScenarioError, match=r"robot has no field 'sped_mps'"):
        load_with_overrides(base, overrides={"robot.sped_mps": 1.0})
    with pytest.raises(ScenarioError, match=r"robot.speed_mps = 9"):
        load_with_overrides(base, overrides={"robot.speed_mps": 9})


def test_cli_set_overrides_and_refuses_a_bad_path(tmp_path: Path, base: Path) -> None:
    out = tmp_path / "run"
    result = runner.invoke(
        app, ["run", str(base), "--out", str(out), "--set", "robot.speed_mps=0.5"]
    )
    assert result.exit_code == 0, result.output
    assert "speed_mps: 0.5" in (out / "config.yaml").read_text()
    result = runner.invoke(app, ["run", str(base), "--out", str(out), "--set", "nav.nope=1"])
    assert result.exit_code == 2
    assert "nav has no field 'nope'" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def sweep_file(folder: Path, grid: str, timeout: float = 300.0) -> Path:
    return write(folder, "sweep.yaml", f"base: base.yaml\ntimeout_s: {timeout}\ngrid:\n{grid}")


def test_sweep_runs_every_point_records_a_crash_and_aggregates_over_seeds(
    tmp_path: Path, base: Path
) -> None:
    path = sweep_file(
        tmp_path,
        "  nav.planner: [serpentine, point_to_point]\n  seed: [0, 1]\n",
    )
    sweep = load_sweep(path)
    assert len(sweep.runs) == 4
    outcomes = run_sweep(sweep, tmp_path / "out", LocalExecutor(2))
    status = {o.run_id: o.status for o in outcomes}
    # point_to_point without a goal fails at planning time: recorded, the others go on.
    assert sorted(status.values()) == ["failed", "failed", "ok", "ok"]
    rows = read_results(tmp_path / "out")
    assert [r["run_id"] for r in rows] == [s.run_id for s in sweep.runs]
    failed = [r for r in rows if r["status"] == "failed"]
    assert all("needs a goal" in r["error"] for r in failed)
    assert {r["seed"] for r in rows} == {"0", "1"}
    with (tmp_path / "out" / "aggregate.csv").open() as handle:
        agg = list(csv.DictReader(handle))
    assert [a["nav.planner"] for a in agg] == ["serpentine", "point_to_point"]
    assert agg[0]["runs"] == "2" and agg[0]["ok"] == "2" and agg[1]["ok"] == "0"
    values = [float(r["distance_driven_m"]) for r in rows if r["status"] == "ok"]
    assert float(agg[0]["distance_driven_m_mean"]) == pytest.approx(sum(values) / 2, rel=1e-6)
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "out" / "results.parquet")
    assert table.num_rows == 4 and "distance_driven_m" in table.column_names
    # Only finished runs have folders; none is half-written.
    finished = sorted(p.name for p in (tmp_path / "out" / "runs").iterdir())
    assert finished == sorted(r["run_id"] for r in rows if r["status"] == "ok")


def test_resume_skips_finished_runs_and_a_timeout_is_recorded(tmp_path: Path, base: Path) -> None:
    sweep = load_sweep(sweep_file(tmp_path, "  seed: [0, 1]\n"))
    out = tmp_path / "out"
    run_sweep(sweep, out, LocalExecutor(2))
    stamp = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    again = run_sweep(sweep, out, LocalExecutor(2), resume=True)
    assert [o.status for o in again] == ["resumed", "resumed"]
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()} == stamp
    long_route = (
        BASE.replace("max_duration_s: 4.0", "max_duration_s: 600")
        .replace("trees_per_row: 4", "trees_per_row: 30")
        .replace("alleys: [0]", "alleys: [0, 1, 0, 1]")
    )
    write(tmp_path, "slow.yaml", long_route)  # several minutes of simulated driving
    sweep = load_sweep(write(tmp_path, "s2.yaml", "base: slow.yaml\ntimeout_s: 3\n"))
    (outcome,) = run_sweep(sweep, tmp_path / "slow", LocalExecutor(1))
    assert outcome.status == "timeout" and "timed out after 3 s" in outcome.error


def test_resume_runs_again_what_another_scenario_left(tmp_path: Path, base: Path) -> None:
    sweep = load_sweep(sweep_file(tmp_path, "  seed: [0, 1]\n"))
    out = tmp_path / "out"
    run_sweep(sweep, out, LocalExecutor(2))
    # The base changes (a slower robot): the finished runs are of another scenario now.
    base.write_text(BASE + "robot:\n  speed_mps: 0.5\n")
    changed = load_sweep(tmp_path / "sweep.yaml")
    stale: list[str] = []
    again = run_sweep(changed, out, LocalExecutor(2), resume=True, stale=stale)
    assert [o.status for o in again] == ["ok", "ok"]
    assert stale == [s.run_id for s in changed.runs]
    rows = read_results(out)
    assert all(float(r["mean_speed_mps"]) < 0.55 for r in rows)
    # Resumed with the same scenario, nothing runs again.
    stale = []
    assert [o.status for o in run_sweep(changed, out, LocalExecutor(2), True, None, stale)] == [
        "resumed",
        "resumed",
    ]
    assert stale == []


def test_a_sweep_with_a_failed_run_exits_1(tmp_path: Path, base: Path) -> None:
    failing = sweep_file(tmp_path, "  nav.planner: [serpentine, point_to_point]\n")
    result = runner.invoke(app, ["sweep", str(failing), "--out", str(tmp_path / "f")])
    assert result.exit_code == 1 and "1/2 runs ok, 1 failed" in result.output
    passing = write(tmp_path, "ok.yaml", f"base: {base.name}\ngrid:\n  seed: [0]\n")
    result = runner.invoke(app, ["sweep", str(passing), "--out", str(tmp_path / "p")])
    assert result.exit_code == 0, result.output


def test_a_bad_sweep_is_refused_before_anything_runs(tmp_path: Path, base: Path) -> None:
    path = sweep_file(tmp_path, "  robot.speed_mps: [1.0, 7.0]\n")
    result = runner.invoke(app, ["sweep", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert str(path) in result.stderr and "robot.speed_mps = 7.0" in result.stderr
    assert not (tmp_path / "out").exists()
    path = sweep_file(tmp_path, "  robot.no_such: [1]\n")
    result = runner.invoke(app, ["sweep", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "robot has no field 'no_such'" in result.stderr


def test_ray_executor_gives_the_same_table_as_local(tmp_path: Path, base: Path) -> None:
    pytest.importorskip("ray")
    sweep = load_sweep(sweep_file(tmp_path, "  robot.speed_mps: [0.5, 1.0]\n"))
    local = run_sweep(sweep, tmp_path / "local", LocalExecutor(2))
    remote = run_sweep(sweep, tmp_path / "ray", RayExecutor(None, 2))
    assert [o.status for o in remote] == ["ok", "ok"]
    assert [o.run_id for o in local] == [o.run_id for o in remote]
    # The tables agree bit for bit except for the wall-clock columns (NaN equal to NaN).
    rows_local, rows_ray = read_results(tmp_path / "local"), read_results(tmp_path / "ray")
    assert len(rows_local) == 2
    for a, b in zip(rows_local, rows_ray, strict=True):
        assert {k: v for k, v in a.items() if k not in WALL_CLOCK} == {
            k: v for k, v in b.items() if k not in WALL_CLOCK
        }
    # A run past the sweep's timeout is cancelled (its worker killed) and recorded.
    long_route = (
        BASE.replace("max_duration_s: 4.0", "max_duration_s: 600")
        .replace("trees_per_row: 4", "trees_per_row: 30")
        .replace("alleys: [0]", "alleys: [0, 1, 0, 1]")
    )
    write(tmp_path, "slow.yaml", long_route)
    write(tmp_path, "slow_then_quick.yaml", "base: slow.yaml\ntimeout_s: 8\ngrid:\n  seed: [0]\n")
    (slow,) = run_sweep(
        load_sweep(tmp_path / "slow_then_quick.yaml"), tmp_path / "slow", RayExecutor(None, 1)
    )
    assert slow.status == "timeout" and "timed out after 8 s" in slow.error


GATE = """name: tiny_gate
scenario: base.yaml
seeds: [0, 1]
criteria:
  - {metric: completion, op: ">=", bound: 0.2, over: each}
  - {metric: tracking_lateral_mean, op: "<", bound: BOUND, over: mean}
"""


def test_gate_passes_fails_and_writes_junit(tmp_path: Path, base: Path) -> None:
    gates = tmp_path / "gates"
    gates.mkdir()
    (gates / "base.yaml").write_text(BASE)
    write(gates, "a.yaml", GATE.replace("BOUND", "0.05"))
    junit = tmp_path / "report" / "junit.xml"
    result = runner.invoke(
        app, ["gate", str(gates / "a.yaml"), "--out", str(tmp_path / "runs"), "--junit", str(junit)]
    )
    assert result.exit_code == 0, result.output
    root = ET.parse(junit).getroot()
    assert root.get("tests") == "2" and root.get("failures") == "0"
    write(gates, "a.yaml", GATE.replace("BOUND", "0.0001"))
    result = runner.invoke(
        app, ["gate", str(gates / "a.yaml"), "--out", str(tmp_path / "runs"), "--junit", str(junit)]
    )
    assert result.exit_code == 1
    assert "FAIL tiny_gate [all] tracking_lateral_mean: actual" in result.output
    root = ET.parse(junit).getroot()
    assert root.get("failures") == "1"
    failure = root.find(".//testcase/failure")
    assert failure is not None and "expected < 0.0001" in failure.get("message", "")
    check_junit_10(root)


# The Jenkins xUnit plugin's junit-10.xsd (what Jenkins, GitLab and most CI readers accept),
# as rules: the elements each may hold, and the attributes it must have.
JUNIT_10_CHILDREN = {
    "testsuites": {"testsuite"},
    "testsuite": {"testsuite", "properties", "testcase", "system-out", "system-err"},
    "testcase": {"skipped", "error", "failure", "system-out", "system-err"},
}
JUNIT_10_REQUIRED = {
    "testsuite": {"name", "tests", "failures", "errors"},
    "testcase": {"name"},
}
SUREFIRE_TIME = r"(([0-9]{0,3},)*[0-9]{3}|[0-9]{0,3})*(\.[0-9]*)?"


def check_junit_10(root: ET.Element) -> None:
    """Fail if ``root`` breaks junit-10.xsd (structure, required attributes, time format)."""
    import re

    assert root.tag == "testsuites"
    for element in root.iter():
        allowed = JUNIT_10_CHILDREN.get(element.tag)
        if allowed is not None:
            for child in element:
                assert child.tag in allowed, f"<{child.tag}> inside <{element.tag}>"
        missing = JUNIT_10_REQUIRED.get(element.tag, set()) - set(element.attrib)
        assert not missing, f"<{element.tag}> lacks {sorted(missing)}"
        if element.tag in ("testsuites", "testsuite") and "time" in element.attrib:
            assert re.fullmatch(SUREFIRE_TIME, element.attrib["time"]), element.attrib["time"]
    # The counts agree with the cases.
    for suite in root.iter("testsuite"):
        cases = suite.findall("testcase")
        assert int(suite.attrib["tests"]) == len(cases)
        assert int(suite.attrib["failures"]) == sum(c.find("failure") is not None for c in cases)
        assert int(suite.attrib["errors"]) == sum(c.find("error") is not None for c in cases)


def test_junit_has_errors_for_runs_that_did_not_finish_and_sane_names_and_times(
    tmp_path: Path, base: Path
) -> None:
    """junit-10.xsd; a timed-out point is an error; classnames one dot; times add up."""
    write(tmp_path, "a.yaml", GATE.replace("BOUND", "0.05"))
    gate = load_gate(tmp_path / "a.yaml")
    assert len(gate.sweep.runs) == 2  # seeds 0, 1: one grid point
    ok = [
        RunOutcome(
            gate.sweep.runs[0].run_id,
            STATUS_OK,
            "",
            {"completion": 1.0, "tracking_lateral_mean": 0.01},
            40.0,
        ),
        RunOutcome(gate.sweep.runs[1].run_id, STATUS_TIMEOUT, "timed out after 30 s", {}, 30.0),
    ]
    cases = evaluate(gate, ok)
    assert [c.errored for c in cases] == [True, True]
    assert sum(c.seconds for c in cases) == pytest.approx(70.0)  # the runs' time, shared
    passed = CaseResult(
        "other gate",
        "nav.localizer=ndt, seed=0",
        Criterion("completion", ">=", 1.0, "each"),
        1.0,
        True,
        "all 1 runs pass; worst 1",
        12.5,
    )
    failed = CaseResult(
        "other gate",
        "nav.localizer=ndt, seed=0",
        Criterion("rtf", ">", 2.0, "mean"),
        1.5,
        False,
        "actual 1.5, expected > 2",
        12.5,
    )
    path = tmp_path / "junit.xml"
    write_junit([GateResult(gate, cases, 41.0), GateResult(gate, [passed, failed], 25.0)], path)
    root = ET.parse(path).getroot()
    check_junit_10(root)
    assert (root.get("tests"), root.get("failures"), root.get("errors")) == ("4", "1", "2")
    suites = root.findall("testsuite")
    assert [s.get("time") for s in suites] == ["41.000", "25.000"]
    errors = root.findall(".//testcase/error")
    assert len(errors) == 2 and "timed out after 30 s" in errors[0].get("message", "")
    assert all(c.find("failure") is None for c in suites[0].findall("testcase"))
    names = [c.get("classname", "") for c in root.iter("testcase")]
    assert names[-1] == "other_gate.nav_localizer=ndt_seed=0"
    assert all(n.count(".") == 1 and " " not in n and "," not in n for n in names)
    # A case's time is its point's run time over the point's criteria, not the gate's.
    assert [c.get("time") for c in root.iter("testcase")] == [
        "35.000",
        "35.000",
        "12.500",
        "12.500",
    ]


def test_a_gate_name_cannot_write_outside_out(tmp_path: Path, base: Path) -> None:
    gates = tmp_path / "deep" / "gates"
    gates.mkdir(parents=True)
    (gates / "base.yaml").write_text(BASE)
    write(gates, "a.yaml", GATE.replace("BOUND", "0.05").replace("tiny_gate", "../../x y"))
    out = tmp_path / "deep" / "out"
    result = runner.invoke(app, ["gate", str(gates / "a.yaml"), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert [p.name for p in out.iterdir()] == ["_.._x_y"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["base.yaml", "deep"]
    assert load_gate(gates / "a.yaml").name == "../../x y"  # reported as written


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("  - {metric: no_such_metric, op: '<', bound: 1}\n", "no_such_metric"),
        ("  - {metric: completion, op: '~', bound: 1}\n", "op = '~'"),
        ("  - {metric: completion, op: '<', bound: high}\n", "bound = 'high'"),
    ],
)
def test_a_bad_gate_exits_2_naming_the_field(
    tmp_path: Path, base: Path, text: str, fragment: str
) -> None:
    path = write(tmp_path, "g.yaml", "scenario: base.yaml\ncriteria:\n" + text)
    with pytest.raises(GateError, match="criteria"):
        load_gate(path)
    result = runner.invoke(app, ["gate", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and fragment in result.stderr
    assert not (tmp_path / "o").exists()


def test_results_json_per_run_matches_the_table(tmp_path: Path, base: Path) -> None:
    sweep = load_sweep(sweep_file(tmp_path, "  seed: [3]\n"))
    (outcome,) = run_sweep(sweep, tmp_path / "out", LocalExecutor(1))
    metrics = json.loads((tmp_path / "out" / "runs" / outcome.run_id / "metrics.json").read_text())
    (row,) = read_results(tmp_path / "out")
    assert float(row["completion"]) == pytest.approx(metrics["completion"]["value"])


def test_ctrl_c_keeps_the_finished_runs(tmp_path: Path, base: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    write(tmp_path, "fast.yaml", BASE.replace("max_duration_s: 4.0", "max_duration_s: 2.0"))
    # One quick run, then one that takes minutes: interrupt during the second.
    sweep = write(
        tmp_path,
        "s.yaml",
        "base: fast.yaml\nruns:\n  - {}\n  - {sim.max_duration_s: 600, orchard.trees_per_row: 30,"
        " route.alleys: [0, 1, 0, 1]}\n",
    )
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "orchard_sim",
            "sweep",
            str(sweep),
            "--out",
            str(out),
            "--workers",
            "1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A suite started in the background (`cmd &`) has SIGINT ignored, and a child inherits
        # that: give the sweep the default a user's terminal gives it.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not (out / "runs" / "000" / "metrics.json").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(2.0)  # the second run is under way
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "finished runs are kept" in stderr
    assert (out / "runs" / "000" / "metrics.json").exists()
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert runs == ["000"]  # no half-written folder of the interrupted run
    rows = read_results(out)
    assert [r["run_id"] for r in rows] == ["000"] and rows[0]["status"] == "ok"


def test_a_run_of_many_overrides_gets_a_folder_name_a_file_system_takes(
    tmp_path: Path, base: Path
) -> None:
    # A gate that set a dozen fields (scenarios/ci/faults_april_lio_sam.yaml) made run
    # folder names longer than the 255 bytes a file name may have: every run failed with
    # "File name too long".
    many = """\
  sensors.lidar.enabled: [true]
  sensors.camera.enabled: [true]
  sensors.camera.mount: [left]
  sensors.camera.rate_hz: [5.0]
  orchard.tags.height_m: [0.8]
  orchard.tags.spacing_m: [5.0]
  orchard.trees_per_row: [12]
  route.alleys: [[0]]
  sim.max_duration_s: [45.0]
  realism.gnss.time_to_first_fix_s: [0.0]
  realism.gnss.rtk_convergence_s: [0.0]
  faults: [[{kind: lidar_blackout, start_s: 12.0, duration_s: 3.0},
            {kind: kidnap, start_s: 22.0, offset_m: [1.0, 0.0]}]]
  seed: [0]
"""
    (run,) = load_sweep(sweep_file(tmp_path, many)).runs
    assert run.run_id.startswith("000-enabled=true-enabled=true-mount=left-rate_hz=5.0")
    assert len(run.run_id) <= 4 + 100
    (tmp_path / f".{run.run_id}-seed=0.tmp1234").mkdir()  # as the executor makes it
