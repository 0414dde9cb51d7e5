"""Reports of a sweep and of a run: the plots and the table are written and hold the runs."""

from __future__ import annotations

from pathlib import Path

import matplotlib.colors as mcolors
import matplotlib.image as mpimg
import numpy as np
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
        "name: tiny_sweep\nbase: base.yaml\n"
        "grid:\n  nav.localizer: [gnss_ins_ekf, oracle]\n  seed: [0, 1]\n"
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
    assert (run / "report.md").read_text().startswith("# Run tiny (seed ")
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


def test_every_plot_is_labelled_titled_by_name_with_legends_off_the_data(
    sweep_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Axis labels with units, titles from the sweep's name (not its folder), one GNSS panel
    per grid point, legends outside the axes, fix states in colours the plan does not use."""
    from orchard_sim.viz import report

    figures = {}
    save = report._save

    def keep(fig, path):  # type: ignore[no-untyped-def]
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        axes = []
        for ax in fig.axes:
            legend = ax.get_legend()
            axes.append(
                {
                    "x": ax.get_xlabel(),
                    "y": ax.get_ylabel(),
                    "title": ax.get_title(),
                    "box": ax.get_window_extent(renderer),
                    "legend": None if legend is None else legend.get_window_extent(renderer),
                    "colours": {
                        tuple(np.round(c.get_facecolor()[0][:3], 3))
                        for c in ax.collections
                        if len(c.get_facecolor())
                    },
                }
            )
        suptitle = fig._suptitle.get_text() if fig._suptitle is not None else ""
        figures[path.name] = (axes, suptitle)
        save(fig, path)

    monkeypatch.setattr(report, "_save", keep)
    result = runner.invoke(app, ["report", str(sweep_dir)])
    assert result.exit_code == 0, result.output
    assert set(figures) == set(PLOTS)
    for name, (axes, suptitle) in figures.items():
        titles = " ".join([suptitle, *(a["title"] for a in axes)])
        assert "tiny_sweep" in titles and "Sweep out" not in titles, name
        assert axes[-1]["x"], name  # stacked panels share the bottom one's x label
        for a in axes:
            assert "(" in a["y"] and ")" in a["y"], (name, a["y"])  # a quantity and its unit
            if a["legend"] is not None:
                assert not a["legend"].overlaps(a["box"]), name
    gnss_axes, _ = figures["gnss_fix_state.png"]
    assert len(gnss_axes) == 2  # a panel per grid point
    tree = tuple(np.round(mcolors.to_rgb(report.TREE_COLOUR), 3))
    fix = {tuple(np.round(mcolors.to_rgb(c), 3)) for c, _ in report.FIX_COLOURS.values()}
    assert tree not in fix
    assert any(fix & a["colours"] for a in gnss_axes)  # fixes are drawn
