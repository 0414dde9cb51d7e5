"""Reports of a sweep and of a run: the plots and the table are written and hold the runs."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import pytest
from typer.testing import CliRunner

from orchard_sim.cli import app

runner = CliRunner()

BASE = """name: tiny
orchard: {n_rows: 3, trees_per_row: 4}
route: {alleys: [0]}
sensors: {lidar: {enabled: false}}
sim: {max_duration_s: 6.0}
"""
PLOTS = ("trajectories.png", "errors_over_distance.png", "error_boxplots.png", "gnss_fix_state.png")


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("report")
    (folder / "base.yaml").write_text(BASE)
    (folder / "sweep.yaml").write_text(
        "base: base.yaml\ngrid:\n  nav.localizer: [gnss_ins_ekf, oracle]\n  seed: [0, 1]\n"
    )
    result = runner.invoke(app, ["sweep", str(folder / "sweep.yaml"), "--out", str(folder / "out")])
    assert result.exit_code == 0, result.output
    return folder / "out"


def test_sweep_report_has_every_plot_and_a_row_per_grid_point(sweep_dir: Path) -> None:
    result = runner.invoke(app, ["report", str(sweep_dir)])
    assert result.exit_code == 0, result.output
    text = (sweep_dir / "report.md").read_text()
    assert "4 runs, 2 grid points" in text
    assert "| localizer=gnss_ins_ekf | 2 |" in text and "| localizer=oracle | 2 |" in text
    for name in PLOTS:
        image = mpimg.imread(sweep_dir / name)
        assert image.shape[0] > 300 and image.shape[1] > 500
        assert image.std() > 0.01  # not a blank canvas
        assert f"({name})" in text


def test_run_report_and_bad_folder(sweep_dir: Path, tmp_path: Path) -> None:
    run = next((sweep_dir / "runs").iterdir())
    result = runner.invoke(app, ["report", str(run)])
    assert result.exit_code == 0, result.output
    assert (run / "report.md").read_text().startswith(f"# Run {run.name}")
    result = runner.invoke(app, ["report", str(tmp_path / "nothing")])
    assert result.exit_code == 2
    assert "neither a sweep" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_a_reference_puts_the_study_beside_the_runs(sweep_dir: Path, tmp_path: Path) -> None:
    reference = tmp_path / "study.yaml"
    reference.write_text(
        "title: a study\nrows:\n"
        "  - {metric: completion, grid: 'localizer=oracle', study: 'all done', op: '<', bound: 2}\n"
        "  - {metric: collisions, grid: '', study: 'none', op: '<', bound: 0}\n"
    )
    result = runner.invoke(app, ["report", str(sweep_dir), "--reference", str(reference)])
    assert result.exit_code == 0, result.output
    text = (sweep_dir / "report.md").read_text()
    assert "## Beside the study: a study" in text
    assert "| completion | localizer=oracle | all done |" in text and "| yes |" in text
    assert "| completion | localizer=gnss_ins_ekf |" not in text  # not named in the row
    assert text.count("| collisions | localizer=") == 2 and "| no |" in text  # 0 < 0 is false
