"""The receiver calibration the filters believe: the fit, and the committed table it made."""

from __future__ import annotations

import csv
import inspect
from pathlib import Path

import numpy as np
import pytest

from nav_stack.localization.gnss_ins_ekf import GnssInsEkf, believed_gnss_sd_m
from nav_stack.messages import Extrinsics, FixQuality, NavContext
from orchard_sim.sensors.gnss_calibration import (
    CALIBRATION_SESSIONS,
    calibration_session,
    fit_receiver,
    main,
)

TABLE = Path(__file__).resolve().parents[2] / "scenarios" / "calibration" / "gnss_receiver.csv"


def _table() -> dict[tuple[str, str], dict[str, str]]:
    with TABLE.open(newline="") as handle:
        return {(row["session"], row["quality"]): row for row in csv.DictReader(handle)}


def _synthetic(
    rng: np.random.Generator, n: int, scale: float, excess_scale: float, open_sd_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` fixes reporting up to 1.6x the open-sky SD, whose errors have the believed SD."""
    horizontal = open_sd_m * rng.uniform(1.0, 1.6, n)
    reported = np.column_stack([horizontal, horizontal, 2.0 * horizontal])
    sd = believed_gnss_sd_m(reported, scale, excess_scale, open_sd_m)
    return reported, sd * rng.standard_normal((n, 3))


def test_the_fit_finds_each_qualitys_calibration_and_leaves_wrong_fixes_out() -> None:
    rng = np.random.default_rng(0)
    n = 30_000
    truth = {  # (scale, excess_scale, open_sd_m)
        FixQuality.RTK_FIXED: (2.0, 5.0, 0.0075),
        FixQuality.RTK_FLOAT: (3.0, 0.0, 0.15),
        FixQuality.DGPS: (1.5, 3.0, 1.0),
    }
    parts = [_synthetic(rng, n, *fit) for fit in truth.values()]
    quality = np.repeat([int(q) for q in truth], n)
    reported = np.concatenate([p[0] for p in parts])
    error = np.concatenate([p[1] for p in parts])
    wrong = (rng.random(3 * n) < 0.01) & (quality == FixQuality.RTK_FIXED)
    error[wrong, :2] += 0.3  # a wrong integer fix: decimetres off, reporting a centimetre
    fits = fit_receiver(quality, reported, error)
    # 30,000 fixes (two axes each) give the squared factors to ~1 %; clipping a Gaussian at
    # 3.29 sigma leaves 0.993 of its RMS.
    for name, (scale, excess_scale, open_sd_m) in zip(
        ("fixed", "float", "single"), truth.values(), strict=True
    ):
        assert fits[name].scale == pytest.approx(scale, rel=0.03), name
        assert fits[name].excess_scale == pytest.approx(excess_scale, rel=0.1, abs=0.3), name
        assert fits[name].open_sd_m == pytest.approx(open_sd_m, rel=1e-3), name
        assert fits[name].max_excess == pytest.approx(0.6, abs=1e-3), name  # the range drawn
        assert fits[name].fixes == n  # DGPS counts as standalone
    assert fits["fixed"].clipped_fraction == pytest.approx(0.011, abs=0.002)
    # The fitted SD explains the errors across the reported range: RMS of error / believed
    # near 1 in the lowest and highest third (a single factor, 2.65, is 21 % off at both ends).
    fixed = quality == FixQuality.RTK_FIXED
    ratio = error[fixed & ~wrong, :2] / fits["fixed"].believed_sd_m(reported[fixed & ~wrong])[:, :2]
    horizontal = reported[fixed & ~wrong, 0]
    for band in (
        horizontal < np.quantile(horizontal, 1 / 3),
        horizontal > np.quantile(horizontal, 2 / 3),
    ):
        assert np.sqrt(np.mean(ratio[band] ** 2)) == pytest.approx(1.0, abs=0.04)


def test_the_filters_believe_the_committed_calibration() -> None:
    pooled = {quality: row for (session, quality), row in _table().items() if session == "pooled"}
    defaults = inspect.signature(GnssInsEkf.__init__).parameters
    for prefix, quality in (("gnss", "fixed"), ("gnss_float", "float"), ("gnss_single", "single")):
        row = pooled[quality]
        assert defaults[f"{prefix}_sigma_scale"].default == round(float(row["scale"]), 1)
        assert defaults[f"{prefix}_excess_scale"].default == round(float(row["excess_scale"]), 1)
        assert defaults[f"{prefix}_open_sd_m"].default == pytest.approx(
            float(row["open_sd_m"]), rel=1e-3
        )
        assert defaults[f"{prefix}_max_excess"].default == round(float(row["max_excess"]), 2)


Session = tuple[np.ndarray, np.ndarray, np.ndarray]


@pytest.fixture(scope="module")
def dense_sessions() -> dict[int, Session]:
    """The five dense-canopy calibration sessions (about 20 s each)."""
    return {
        seed: calibration_session(seed, site)
        for site, seed in CALIBRATION_SESSIONS
        if site == "dense"
    }


def test_the_calibration_sessions_give_their_committed_rows(
    dense_sessions: dict[int, Session],
) -> None:
    # The table is what the receiver model does now: a change to the model that moves it
    # means running ``make calibrate-gnss`` again (and the filters' defaults with it).
    table = _table()
    for seed, data in dense_sessions.items():
        fits = fit_receiver(*data)
        for quality in ("fixed", "float", "single"):
            row = table[(str(seed), quality)]
            assert row["site"] == "dense"
            assert fits[quality].fixes == int(row["fixes"])
            if fits[quality].fixes:
                assert fits[quality].scale == pytest.approx(float(row["scale"]), abs=5e-5)
                assert fits[quality].excess_scale == pytest.approx(
                    float(row["excess_scale"]), abs=5e-5
                )


def test_under_a_dense_canopy_the_filters_belief_holds_where_one_factor_did_not(
    dense_sessions: dict[int, Session],
) -> None:
    # The RTK fixed fixes of the dense sessions (their errors correlated over two minutes:
    # five sessions of 20 minutes are some 100 independent draws per axis, the RMS good to
    # ~7 %), in the third that reported the most (the most sky lost), against the filter's
    # default belief and against the same filter without the excess term (one factor per
    # quality, the belief before): measured 1.00 and 1.17. Wrong fixes (beyond 3.29
    # believed SDs) are the gate's, as in the fit.
    quality, reported, error = (
        np.concatenate(p) for p in zip(*dense_sessions.values(), strict=True)
    )
    mount = Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    context = NavContext((34.3, 108.07, 450.0), np.zeros(3), mount, mount)
    fixed = (quality == FixQuality.RTK_FIXED) & np.isfinite(error[:, 0])
    top = reported[fixed, 0] >= np.quantile(reported[fixed, 0], 2 / 3)

    def rms_of_top_third(ekf: GnssInsEkf) -> float:
        sd = np.array([ekf.believed_sd_m(FixQuality.RTK_FIXED, r) for r in reported[fixed]])
        ratio = error[fixed, :2] / sd[:, :2]
        inside = np.all(np.abs(ratio) <= 3.29, axis=1)
        return float(np.sqrt(np.mean(ratio[top & inside] ** 2)))

    assert rms_of_top_third(GnssInsEkf(context)) == pytest.approx(1.0, abs=0.1)
    assert rms_of_top_third(GnssInsEkf(context, gnss_excess_scale=0.0)) > 1.1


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
