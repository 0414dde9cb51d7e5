"""The receiver calibration the filters believe: the fit, and the committed table it made."""

from __future__ import annotations

import csv
import inspect
from pathlib import Path

import numpy as np
import pytest

from nav_stack.localization.gnss_ins_ekf import GnssInsEkf
from nav_stack.messages import FixQuality
from orchard_sim.sensors.gnss_calibration import (
    CALIBRATION_SEEDS,
    calibration_session,
    main,
    sigma_scales,
)

TABLE = Path(__file__).resolve().parents[2] / "scenarios" / "calibration" / "gnss_receiver.csv"


def _table() -> dict[tuple[str, str], dict[str, str]]:
    with TABLE.open(newline="") as handle:
        return {(row["session"], row["quality"]): row for row in csv.DictReader(handle)}


def test_the_fit_finds_each_qualitys_factor_and_leaves_wrong_fixes_out() -> None:
    rng = np.random.default_rng(0)
    n = 20_000
    factors = {FixQuality.RTK_FIXED: 2.0, FixQuality.RTK_FLOAT: 3.0, FixQuality.DGPS: 1.5}
    quality = np.repeat([int(q) for q in factors], n)
    reported = rng.uniform(0.005, 0.02, (3 * n, 3))
    error = (
        reported * np.repeat(list(factors.values()), n)[:, None] * rng.standard_normal((3 * n, 3))
    )
    wrong = rng.random(3 * n) < 0.01
    wrong &= quality == FixQuality.RTK_FIXED
    error[wrong, :2] += 0.3  # a wrong integer fix: decimetres off, reporting a centimetre
    result = sigma_scales(quality, reported, error)
    # Clipping a Gaussian at 3.29 sigma leaves 0.993 of its RMS; 20,000 fixes give ~0.5 %.
    assert result.scale["fixed"] == pytest.approx(2.0, rel=0.02)
    assert result.clipped_fraction["fixed"] == pytest.approx(0.011, abs=0.002)
    assert result.scale["float"] == pytest.approx(3.0, rel=0.02)
    assert result.scale["single"] == pytest.approx(1.5, rel=0.02)  # DGPS counts as standalone
    assert result.fixes == {"fixed": n, "float": n, "single": n}
    # Without the clip 1 % of wrong fixes would be most of the fixed factor (3.5).
    ratio = (
        error[quality == FixQuality.RTK_FIXED, :2] / reported[quality == FixQuality.RTK_FIXED, :2]
    )
    assert np.sqrt(np.mean(ratio**2)) > 3.0


def test_the_filters_believe_the_committed_calibration() -> None:
    pooled = {
        quality: float(row["scale"])
        for (session, quality), row in _table().items()
        if session == "pooled"
    }
    defaults = inspect.signature(GnssInsEkf.__init__).parameters
    for name, quality in (
        ("gnss_sigma_scale", "fixed"),
        ("gnss_float_sigma_scale", "float"),
        ("gnss_single_sigma_scale", "single"),
    ):
        assert defaults[name].default == round(pooled[quality], 1), name


def test_a_calibration_session_gives_its_committed_row() -> None:
    # The table is what the receiver model does now: a change to the model that moves it
    # means running ``make calibrate-gnss`` again (and the filters' defaults with it).
    seed = CALIBRATION_SEEDS[0]
    result = sigma_scales(*calibration_session(seed))
    table = _table()
    for quality in ("fixed", "float", "single"):
        row = table[(str(seed), quality)]
        assert result.fixes[quality] == int(row["fixes"])
        assert result.scale[quality] == pytest.approx(float(row["scale"]), abs=5e-5)


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        ([], "usage"),
        (["a.csv", "b.csv"], "usage"),
        (["{tmp}/missing/out.csv"], "no such folder"),
        (["{tmp}"], "is a folder"),
        (["{tmp}/thesis.csv"], "not a calibration table"),
    ],
)
def test_bad_arguments_exit_2_with_one_line_before_any_session(
    argv: list[str], expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    thesis = tmp_path / "thesis.csv"
    thesis.write_text("my results\n")
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1
    assert thesis.read_text() == "my results\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis.csv"]
