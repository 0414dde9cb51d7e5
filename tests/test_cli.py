"""The command line: what it writes, and how it refuses bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from orchard_sim.cli import app
from orchard_sim.sim.truth import GroundTruth, read_tum

REPO = Path(__file__).resolve().parents[1]
runner = CliRunner()

SMALL = """name: small
seed: 2
orchard:
  n_rows: 3
  trees_per_row: 5
route:
  alleys: [1, 0]
"""


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    path = tmp_path / "small.yaml"
    path.write_text(SMALL)
    return path


def test_help_lists_the_commands() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "world" in result.output and "run" in result.output


def test_run_writes_config_truth_and_metrics(tmp_path: Path, scenario: Path) -> None:
    out = tmp_path / "results" / "small"
    result = runner.invoke(app, ["run", str(scenario), "--out", str(out), "--seed", "5"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == [
        "calibration.yaml",
        "calibration_truth.yaml",
        "config.yaml",
        "estimate.tum",
        "gnss.csv",
        "imu.npz",
        "metrics.json",
        "orchard.csv",
        "path.csv",
        "truth.npz",
        "truth.tum",
        "vector_map",
        "wheel_odometry.npz",
    ]
    gnss = np.loadtxt(out / "gnss.csv", delimiter=",", skiprows=1)
    assert gnss.shape[1] == 14 and len(gnss) > 100
    metrics = json.loads((out / "metrics.json").read_text())
    for name in (
        "distance_driven_m",
        "duration_s",
        "collisions",
        "tracking_lateral_mean",
        "loc_ate_rmse",
        "localizer_update_p95",
        "rtf",
        "gnss_fixed_fraction",
        "lidar_points_per_scan",
    ):
        assert set(metrics[name]) >= {"value", "unit"}
    assert metrics["distance_driven_m"]["unit"] == "m"
    assert metrics["route_completed"]["value"] == 1.0
    assert "seed: 5" in (out / "config.yaml").read_text()
    t, xyz, quat = read_tum(out / "truth.tum")
    truth = GroundTruth.load_npz(out / "truth.npz")
    np.testing.assert_allclose(xyz, truth.position_m, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-5)
    assert t[-1] == pytest.approx(metrics["duration_s"]["value"], abs=1e-6)
    # The route starts in alley 1 (y = 9 m) and ends in alley 0 (y = 3 m).
    assert xyz[0, 1] == pytest.approx(9.0, abs=0.05)
    assert xyz[-1, 1] == pytest.approx(3.0, abs=0.1)


def test_world_exports_mjcf_and_survey(tmp_path: Path, scenario: Path) -> None:
    mjcf, survey = tmp_path / "orchard.xml", tmp_path / "trees.csv"
    result = runner.invoke(
        app, ["world", str(scenario), "--export-mjcf", str(mjcf), "--export-survey", str(survey)]
    )
    assert result.exit_code == 0, result.output
    model = mujoco.MjModel.from_xml_path(str(mjcf))
    assert model.ngeom > 100 and model.nu == 4
    header, *rows = survey.read_text().splitlines()
    assert header.startswith("kind,row,index,x_m,y_m")
    assert sum(r.startswith("tree,") for r in rows) == 15
    # The survey builds the same orchard back.
    twin = tmp_path / "twin.yaml"
    twin.write_text(SMALL.replace("  n_rows: 3\n", f"  n_rows: 3\n  survey_path: {survey}\n"))
    again = runner.invoke(app, ["world", str(twin), "--export-survey", str(tmp_path / "b.csv")])
    assert again.exit_code == 0, again.output
    assert (tmp_path / "b.csv").read_text() == survey.read_text()


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("orchard:\n  n_rowz: 3\n", "orchard.n_rowz = 3: unknown field"),
        ("orchard:\n  row_spacing_m: -1\n", "orchard.row_spacing_m = -1"),
        ("sim:\n  control_rate_hz: 33\n", "sim.control_rate_hz = 33"),
        ("robot:\n  speed_mps: fast\n", "robot.speed_mps = 'fast'"),
        # NaN and infinity are not numbers a field can take (they ran to NaN results).
        (
            "orchard:\n  row_heading_deg: .nan\n",
            "orchard.row_heading_deg = nan: Input should be a finite",
        ),
        (
            "orchard:\n  tree_spacing_m: .inf\n",
            "orchard.tree_spacing_m = inf: Input should be a finite",
        ),
        ("sensors:\n  gnss:\n    origin_height_m: .inf\n", "origin_height_m = inf"),
        # A repeated key would win silently; aliases can expand without bound.
        ("robot:\n  speed_mps: 1.0\n  speed_mps: 2.0\n", ":3: duplicate key 'speed_mps'"),
        ("a: &a [1, 1, 1]\nb: [*a, *a, *a]\n", ":2: aliases (*name) are not allowed"),
        # Found only when the orchard is laid out: more tags than the family has ids.
        ("orchard: {n_rows: 10, trees_per_row: 60}\n", "orchard.tags: 360 brackets need 720"),
    ],
)
def test_bad_scenarios_exit_2_with_one_line(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(path), "--out", str(out)])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert str(path) in lines[0] and fragment in lines[0]
    assert not out.exists()


def test_a_scenario_that_is_not_utf8_exits_2_naming_the_byte(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_bytes(b"name: x\norchard: {n_rows: \xff}\n")
    result = runner.invoke(app, ["run", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert lines == [f"orchard-sim: error: {path}: the scenario is not UTF-8 text (byte 26)"]


def test_bad_survey_and_unwritable_export_exit_2(tmp_path: Path, scenario: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("kind,row,index,x_m,y_m\npost,0,0,0,zero\n")
    twin = tmp_path / "twin.yaml"
    twin.write_text(SMALL.replace("  n_rows: 3\n", f"  n_rows: 3\n  survey_path: {bad}\n"))
    result = runner.invoke(app, ["world", str(twin)])
    assert result.exit_code == 2
    assert f"{bad}:2: y_m = 'zero'" in result.stderr
    result = runner.invoke(
        app, ["world", str(scenario), "--export-mjcf", str(tmp_path / "missing" / "o.xml")]
    )
    assert result.exit_code == 2
    assert "does not exist" in result.stderr
    # A folder where a file is wanted: one line naming it, and no temporary left behind.
    folder = tmp_path / "a_folder"
    folder.mkdir()
    result = runner.invoke(app, ["world", str(scenario), "--export-survey", str(folder)])
    assert result.exit_code == 2 and f"{folder}: --export-survey: is a folder" in result.stderr
    assert list(folder.iterdir()) == [] and not list(tmp_path.glob(".*tmp*"))


def test_a_failed_run_leaves_earlier_results_intact(tmp_path: Path, scenario: Path) -> None:
    out = tmp_path / "results"
    assert runner.invoke(app, ["run", str(scenario), "--out", str(out)]).exit_code == 0
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    bad = tmp_path / "bad.yaml"
    bad.write_text(SMALL.replace("alleys: [1, 0]", "alleys: [5]"))
    result = runner.invoke(app, ["run", str(bad), "--out", str(out)])
    assert result.exit_code == 2
    assert "route" in result.stderr and "alley 5" in result.stderr
    assert {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_run_and_map_never_replace_what_the_user_owns(
    tmp_path: Path, scenario: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    thesis = tmp_path / "mine"
    thesis.mkdir()
    (thesis / "thesis.txt").write_text("two years of work")
    notes = tmp_path / "notes.txt"
    notes.write_text("keep me")
    for command, target in (("run", thesis), ("map", thesis), ("run", notes)):
        result = runner.invoke(app, [command, str(scenario), "--out", str(target)])
        assert result.exit_code == 2, result.output
        assert len(result.stderr.strip().splitlines()) == 1 and str(target) in result.stderr
    assert (thesis / "thesis.txt").read_text() == "two years of work"
    assert sorted(p.name for p in thesis.iterdir()) == ["thesis.txt"]
    assert notes.read_text() == "keep me"
    # The current folder is refused before anything runs, not after the run.
    monkeypatch.chdir(thesis)
    result = runner.invoke(app, ["run", str(scenario), "--out", "."])
    assert result.exit_code == 2 and "current folder" in result.stderr
    # An empty folder, and an earlier run's folder, are fine (the latter is replaced).
    empty = tmp_path / "empty"
    empty.mkdir()
    assert runner.invoke(app, ["run", str(scenario), "--out", str(empty)]).exit_code == 0
    assert runner.invoke(app, ["run", str(scenario), "--out", str(empty)]).exit_code == 0


def test_console_script_exits_2_without_traceback(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("orchard:\n  tree_spacing_m: -3\n")
    proc = subprocess.run(
        [sys.executable, "-m", "orchard_sim", "run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1
    assert "orchard.tree_spacing_m = -3" in proc.stderr


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["run", "x.yaml", "--out", "o", "--seed", "-1"], "run: Invalid value for '--seed'"),
        (["sweep", "x.yaml", "--out", "o", "--workers", "0"], "Invalid value for '--workers'"),
        (["run", "x.yaml", "--nope"], "run: No such option: --nope"),
        (["run"], "run: Missing argument"),
        (["frobnicate"], "No such command 'frobnicate'"),
    ],
)
def test_bad_options_are_one_line_not_a_usage_box(tmp_path: Path, args, fragment) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "orchard_sim", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("orchard-sim: error: ")
    assert fragment in proc.stderr and proc.stdout == ""


def test_a_saved_vector_map_can_be_driven_again_and_a_broken_one_is_refused(
    tmp_path: Path, scenario: Path
) -> None:
    first = tmp_path / "first"
    assert runner.invoke(app, ["run", str(scenario), "--out", str(first)]).exit_code == 0
    again = tmp_path / "again.yaml"
    again.write_text(SMALL + f"nav:\n  vector_map_path: {first / 'vector_map'}\n")
    second = tmp_path / "second"
    result = runner.invoke(app, ["run", str(again), "--out", str(second)])
    assert result.exit_code == 0, result.output
    # Arc length, x, y, heading: the CSV keeps 0.1 mm, so the same path within that.
    np.testing.assert_allclose(
        np.loadtxt(second / "path.csv", delimiter=",", skiprows=1)[:, :4],
        np.loadtxt(first / "path.csv", delimiter=",", skiprows=1)[:, :4],
        atol=5e-4,
    )
    node = first / "vector_map" / "node.csv"
    node.write_text(node.read_text().replace("\n2,", "\n2,x", 1))
    result = runner.invoke(app, ["run", str(again), "--out", str(tmp_path / "third")])
    assert result.exit_code == 2
    assert f"{node}: line 3: pid = 'x" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "third").exists()


@pytest.mark.parametrize(
    ("method", "fragment"),
    [
        ("slam", "--method = 'slam': not one of ndt, lio_sam"),
        ("ndt,ndt", "names a method twice"),
        # The scenario has no camera: a tag method has nothing to map with (found before the
        # drive, so nothing runs for nothing).
        ("ndt,april_lio_sam", "sensors.camera.enabled = false: --method april_lio_sam"),
    ],
)
def test_map_refuses_a_bad_method_with_one_line(
    tmp_path: Path, scenario: Path, method: str, fragment: str
) -> None:
    out = tmp_path / "maps"
    result = runner.invoke(app, ["map", str(scenario), "--out", str(out), "--method", method])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0]
    assert not out.exists()
