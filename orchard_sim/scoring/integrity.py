"""Whether a localizer knows when it is wrong: NEES, misleading estimates, faults' timings.

A localizer states a covariance and a mode with every estimate. It is *consistent* when its
errors respect the covariance: the normalised estimation error squared (NEES, Bar-Shalom, Li
and Kirubarajan, "Estimation with Applications to Tracking and Navigation", 2001, 5.4) of the
horizontal position, ``e^T P^-1 e`` with ``e`` the 2D error and ``P`` the stated 2 x 2
position covariance, then averages 2 (its degrees of freedom); much more means
over-confidence. An estimate is *misleading* when the localizer does not say ``lost`` and its
NEES passes the 99.9 % quantile of chi-square with 2 degrees of freedom: the error is outside
the region the localizer vouches for (GNSS integrity's "misleading information": an error
beyond the protection level while the system says it is available).

For each scheduled fault (``faults:``) of a run:

- *time to detect*: from the fault's start to the first estimate whose mode differs from the
  mode held when it began, looked for until :data:`DETECT_WITHIN_S` after its end (NaN if the
  mode does not change by then);
- *time to recover*: from the fault's end (or its detection, if later) to the first estimate
  back in that mode, not misleading, stating a horizontal SD no more than twice the one it
  stated when the fault began (an estimate that covers a 3 m error by a 3 m sigma is
  honest, not recovered), and followed by no misleading estimate in the fault's aftermath
  (until :data:`DETECT_WITHIN_S` after its end); NaN if never;
- *silent error*: the largest horizontal error of a misleading estimate from the fault's
  start until it recovered or its aftermath ended, whichever is later (0 if none): what the
  fault cost while the localizer claimed a mode it did not have; and *misleading time*, how
  long its estimates were misleading meanwhile (a kidnap is misleading until the first
  measurement that contradicts it, and no localizer can do better than that).

A fault's silent error and misleading time stop where the next fault begins (the errors from
then on are the next fault's). Estimates are compared with the truth interpolated at their
own stamps (as in
:mod:`orchard_sim.scoring.navigation`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from nav_stack.localization.gnss_ins_ekf import GATE_CHI2_2DOF
from orchard_sim.scoring.metrics import Metric
from orchard_sim.scoring.navigation import EstimateTrack
from orchard_sim.sim.truth import GroundTruth

NEES_GATE_2DOF = GATE_CHI2_2DOF
"""99.9 % quantile of chi-square with 2 degrees of freedom (the localizers' own gate)."""

DETECT_WITHIN_S = 10.0
"""A fault's aftermath: a mode change later than this after its end is not its detection,
and a misleading estimate within it is the fault's."""


def horizontal_errors(truth: GroundTruth, track: EstimateTrack) -> np.ndarray:
    """(N, 2) horizontal position error of each estimate against the truth at its stamp."""
    if len(track) == 0:
        return np.zeros((0, 2))
    true_xy = np.column_stack(
        [np.interp(track.time_s, truth.time_s, truth.position_m[:, k]) for k in range(2)]
    )
    return track.position_m[:, :2] - true_xy


def horizontal_nees(truth: GroundTruth, track: EstimateTrack) -> np.ndarray:
    """(N,) horizontal-position NEES of each estimate; NaN where lost or without covariance."""
    out = np.full(len(track), np.nan)
    if track.covariance is None or len(track) == 0:
        return out
    error = horizontal_errors(truth, track)
    cov = track.covariance[:, :2, :2]
    claims = track.mode != "lost"
    finite = np.all(np.isfinite(cov.reshape(len(track), -1)), axis=1)
    det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
    ok = claims & finite & (det > 0.0)
    e, c = error[ok], cov[ok]
    # e^T C^-1 e for 2 x 2 C, in closed form.
    out[ok] = (
        c[:, 1, 1] * e[:, 0] ** 2
        - (c[:, 0, 1] + c[:, 1, 0]) * e[:, 0] * e[:, 1]
        + c[:, 0, 0] * e[:, 1] ** 2
    ) / det[ok]
    return out


def _horizontal_sd(track: EstimateTrack) -> np.ndarray:
    """(N,) the larger of the stated x and y SDs (inf without a covariance)."""
    if track.covariance is None:
        return np.full(len(track), np.inf)
    return np.sqrt(np.maximum(track.covariance[:, 0, 0], track.covariance[:, 1, 1]))


def _misleading(nees: np.ndarray, track: EstimateTrack) -> np.ndarray:
    """Estimates that claim a mode (not ``lost``) with an error beyond the 99.9 % region.

    An estimate that is not ``lost`` yet states no usable covariance vouches for nothing and
    counts as misleading whatever its error.
    """
    claims = track.mode != "lost"
    return claims & ~(nees <= NEES_GATE_2DOF)


def integrity_metrics(
    truth: GroundTruth, track: EstimateTrack, faults: Sequence[Any] = ()
) -> dict[str, Metric]:
    """NEES, misleading estimates, silent error; per fault: detect, recover, silent error.

    Args:
        truth: Ground truth of the run.
        track: The localizer's estimates, with their covariances.
        faults: The scenario's ``faults`` (anything with ``kind``, ``start_s``, ``end_s``).
    """
    nan = float("nan")
    nees = horizontal_nees(truth, track)
    error = np.linalg.norm(horizontal_errors(truth, track), axis=1)
    misleading = _misleading(nees, track)
    claims = track.mode != "lost"
    stated = np.isfinite(nees)
    out = {
        "loc_nees": Metric(
            float(np.mean(nees[stated])) if stated.any() else nan,
            "",
            "mean horizontal-position NEES (e^T P^-1 e) of the estimates not lost: 2 for a "
            "consistent localizer, more when it is over-confident",
        ),
        "loc_misleading_fraction": Metric(
            float(np.mean(misleading[claims])) if claims.any() else nan,
            "fraction",
            "estimates not lost whose horizontal error is outside the 99.9 % region of their "
            "own covariance (NEES > 13.8)",
        ),
        "loc_silent_error": Metric(
            float(error[misleading].max()) if misleading.any() else 0.0,
            "m",
            "largest horizontal error of an estimate outside its own 99.9 % region while not lost",
        ),
    }
    for k, fault in enumerate(faults):
        later = [f.start_s for f in faults if f.start_s > fault.start_s]
        until_s = min(later, default=float("inf"))
        out.update(
            _fault_metrics(f"fault{k}_{fault.kind}", fault, track, error, misleading, until_s)
        )
    return out


def _fault_metrics(
    prefix: str,
    fault: Any,
    track: EstimateTrack,
    error: np.ndarray,
    misleading: np.ndarray,
    until_s: float,
) -> dict[str, Metric]:
    nan = float("nan")
    t = track.time_s
    before = np.flatnonzero(t < fault.start_s)
    after_start = np.flatnonzero(t >= fault.start_s)
    what = f"{fault.kind} at {fault.start_s:g} s"
    if not len(after_start):
        return {
            f"{prefix}_detect_s": Metric(nan, "s", f"{what}: no estimate after it began"),
            f"{prefix}_recover_s": Metric(nan, "s", f"{what}: no estimate after it began"),
            f"{prefix}_silent_error": Metric(nan, "m", f"{what}: no estimate after it began"),
            f"{prefix}_misleading_s": Metric(nan, "s", f"{what}: no estimate after it began"),
        }
    held = track.mode[before[-1]] if len(before) else track.mode[after_start[0]]
    looked = after_start[t[after_start] <= fault.end_s + DETECT_WITHIN_S]
    changed = looked[track.mode[looked] != held]
    detect = float(t[changed[0]] - fault.start_s) if len(changed) else nan
    from_s = fault.end_s if np.isnan(detect) else max(fault.end_s, fault.start_s + detect)
    k0 = before[-1] if len(before) else after_start[0]
    sd = _horizontal_sd(track)
    # The fault's aftermath: until DETECT_WITHIN_S after its end (or the next fault). An
    # estimate is recovered only if nothing misleading follows it in the aftermath (a gyro
    # knock is harmless for the next epoch and misleading a second later).
    look_end = min(until_s, fault.end_s + DETECT_WITHIN_S)
    bad_later = misleading & (t >= from_s) & (t <= look_end)
    last_bad_s = float(t[bad_later].max()) if bad_later.any() else -np.inf
    good = (
        (track.mode == held)
        & ~misleading
        & (t >= from_s)
        & (t > last_bad_s)
        & (sd <= 2.0 * sd[k0] + 1e-9)
    )
    if good.any():
        first = int(np.flatnonzero(good)[0])
        recover = float(max(t[first] - from_s, 0.0))
        recovered_at = float(t[first])
    else:
        recover, recovered_at = nan, float("inf")
    window = (t >= fault.start_s) & (t <= min(max(recovered_at, look_end), until_s)) & misleading
    held_for = np.diff(t, append=t[-1])  # each estimate stands until the next one
    return {
        f"{prefix}_detect_s": Metric(
            detect, "s", f"{what}: until the localizer's mode changed (NaN: it never did)"
        ),
        f"{prefix}_recover_s": Metric(
            recover,
            "s",
            f"{what}: from its end until the localizer was back in mode {held} and within "
            "its own 99.9 % region (NaN: never)",
        ),
        f"{prefix}_silent_error": Metric(
            float(error[window].max()) if window.any() else 0.0,
            "m",
            f"{what}: largest horizontal error outside the estimate's own 99.9 % region "
            "while not lost, until recovered",
        ),
        f"{prefix}_misleading_s": Metric(
            float(held_for[window].sum()),
            "s",
            f"{what}: time the estimates were outside their own 99.9 % region while not "
            "lost, until recovered",
        ),
    }
