"""How optimistic the GNSS receiver is, by fix quality: the calibration the robot believes.

A receiver reports an SD with each fix that leaves out much of its error (multipath, the
wander of a float solution, reflections off trunks), and by how much depends on the
solution and on how much of the sky the canopy takes. A field team measures that once, by
carrying the receiver through the conditions the robot works in (the headlands, the alleys
under an ordinary canopy and under a dense one) beside a reference that knows where the
antenna is to millimetres (a robotic total station tracking a prism on the antenna pole),
and gives the robot's filters, per fix quality, the SD a fix really has as a function of
what it reports:

    believed = reported * sqrt(scale^2 + (excess_scale * excess)^2)
    excess = reported_h / open_sd - 1, within 0..max_excess

``reported_h`` the larger horizontal SD the fix reports, ``open_sd`` the smallest the
receiver reported at that quality (an open sky) and ``max_excess`` the largest excess the
sessions saw (beyond it the fit is not extrapolated). The receiver's SD grows as the canopy
takes satellites, but its multipath grows faster: under the dense canopy RTK fixed fixes
reporting 1.0 cm were 2.7 cm off per axis (RMS), not the 2.2 cm one factor said (measured
by these sessions). ``scale`` and ``excess_scale`` are the least-squares fit (non-negative) of
the squared error per horizontal axis on ``reported^2`` and ``(reported * excess)^2``.
The filters state that (``gnss_sigma_scale``, ``gnss_excess_scale``, ``gnss_open_sd_m``,
``gnss_max_excess`` and their float and standalone twins of
:class:`nav_stack.localization.gnss_ins_ekf.GnssInsEkf`), never a parameter of the
receiver model.

An RTK fixed solution's error is two things: the correct-integer solution's centimetres,
and now and then a wrong integer fix (decimetres, while reporting a centimetre) that the
filters' gates exist to refuse; its fit is made on the fixes within ``WRONG_FIX_CLIP`` of
the fitted SD (iterated: the 99.9 % two-sided point of a Gaussian), and the share beyond is
reported beside it. A float or standalone solution's tail (reflections, the float's wander)
is its accuracy: the fit takes all its fixes.

:func:`calibration_session` is that session here: the simulated receiver under the field
profile, its antenna carried at walking pace along every alley of a calibration orchard and
straight across the headlands between them, there and back, sampled at its rate; at two
sites (``CALIBRATION_SITES``: the default canopy and a dense one). Its seeds
(``CALIBRATION_SESSIONS``) are no scenario's: the shipped scenarios never see the session's
sky or its noise draws. ``make calibrate-gnss`` runs the sessions and writes
``scenarios/calibration/gnss_receiver.csv``, whose pooled rows the filters' defaults are.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from scipy.optimize import nnls

from nav_stack.atomic_io import atomic_file
from nav_stack.localization.gnss_ins_ekf import believed_gnss_sd_m
from nav_stack.messages import FixQuality
from orchard_sim.config import OrchardConfig, Scenario
from orchard_sim.robot.scout import RIDE_HEIGHT_M, robot_xml_path
from orchard_sim.seeding import sensor_rng, world_rng
from orchard_sim.sensors.gnss import Gnss
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.world import make_layout
from orchard_sim.world.mesh import static_mesh

CALIBRATION_SITES: dict[str, dict[str, object]] = {
    "alleys": {},
    "dense": {
        "tree": {"height_m": 3.5},
        "canopy": {"clusters_per_m": 5.0, "cluster_radius_m": 0.4, "porosity": 0.15},
    },
}
"""Where the sessions are made: six rows of 30 trees with the default canopy (``alleys``),
and with a dense one (``dense``: 3.5 m trees, thick leaf clusters that let 15 % through, the
canopy the dense-canopy scenarios are in), as ``OrchardConfig`` overrides."""

CALIBRATION_SESSIONS: tuple[tuple[str, int], ...] = (
    *(("alleys", seed) for seed in (9001, 9002, 9003, 9004, 9005)),
    *(("dense", seed) for seed in (9006, 9007, 9008, 9009, 9010)),
)
"""(site, seed) of every session; the seeds (orchard, sky, receiver noise) are no scenario's."""

SESSION_S = 1200.0
"""Length of one session (ten correlation times of the fixed solution's error)."""

WRONG_FIX_CLIP = 3.29
"""RTK fixed fixes beyond this many fitted SDs are wrong fixes, not noise (module doc)."""

QUALITY_NAMES = {
    FixQuality.RTK_FIXED: "fixed",
    FixQuality.RTK_FLOAT: "float",
    FixQuality.SINGLE: "single",
}
"""The fix qualities a fit is made for (DGPS fixes count as standalone)."""


@dataclass(frozen=True)
class QualityFit:
    """One fix quality's calibration (module docstring).

    Attributes:
        scale: The reported SD's factor under an open sky.
        excess_scale: How fast the factor grows with the reported SD's excess over
            ``open_sd_m`` (in quadrature).
        open_sd_m: The smallest horizontal SD the receiver reported at this quality.
        max_excess: The largest excess seen (``reported_h / open_sd_m - 1``): the range
            the fit holds over; the filters hold the factor there beyond it.
        fixes: How many fixes it was fitted on (NaN fields when none).
        clipped_fraction: Share of the per-axis errors left out as wrong fixes (RTK fixed
            only; 0 for the others).
    """

    scale: float
    excess_scale: float
    open_sd_m: float
    max_excess: float
    fixes: int
    clipped_fraction: float

    def believed_sd_m(self, reported_sd_m: np.ndarray) -> np.ndarray:
        """(N, 3) the SD of fixes that reported ``reported_sd_m`` (N, 3), as fitted."""
        return believed_gnss_sd_m(
            reported_sd_m, self.scale, self.excess_scale, self.open_sd_m, self.max_excess
        )


def fit_quality(
    reported_sd_m: np.ndarray, error_enu_m: np.ndarray, clip: float | None = None
) -> QualityFit:
    """The fit of one quality's fixes (module docstring).

    Args:
        reported_sd_m: (N, 3) the SD each fix reported (east, north, up), all finite.
        error_enu_m: (N, 3) each fix's true error against the reference.
        clip: Leave out per-axis errors beyond this many fitted SDs (iterated), or None.
    """
    reported = np.asarray(reported_sd_m, dtype=float)
    error = np.asarray(error_enu_m, dtype=float)
    if len(reported) == 0:
        return QualityFit(float("nan"), float("nan"), float("nan"), float("nan"), 0, 0.0)
    horizontal = reported[:, :2].max(axis=1)
    open_sd = float(horizontal.min())
    excess = horizontal / open_sd - 1.0
    sd = reported[:, :2].ravel()
    regressors = np.column_stack([sd**2, (sd * np.repeat(excess, 2)) ** 2])
    squared = error[:, :2].ravel() ** 2
    inside = np.ones(len(sd), dtype=bool)
    for _ in range(100):
        (scale2, excess2), _ = nnls(regressors[inside], squared[inside])
        if clip is None:
            break
        fitted = np.sqrt(regressors @ np.array([scale2, excess2]))
        settled = squared <= (clip * fitted) ** 2
        if np.array_equal(settled, inside):
            break
        inside = settled
    return QualityFit(
        float(np.sqrt(scale2)),
        float(np.sqrt(excess2)),
        open_sd,
        float(excess.max()),
        len(reported),
        float(1.0 - inside.mean()),
    )


def fit_receiver(
    quality: np.ndarray, reported_sd_m: np.ndarray, error_enu_m: np.ndarray
) -> dict[str, QualityFit]:
    """Fit every quality of :data:`QUALITY_NAMES` from a session's fixes.

    Args:
        quality: (N,) each fix's :class:`FixQuality` (DGPS counts as standalone; fixes
            without a solution are left out).
        reported_sd_m: (N, 3) the SD each fix reported (east, north, up).
        error_enu_m: (N, 3) each fix's true error against the reference.
    """
    quality = np.asarray(quality, dtype=int)
    quality = np.where(quality == FixQuality.DGPS, int(FixQuality.SINGLE), quality)
    reported = np.asarray(reported_sd_m, dtype=float)
    error = np.asarray(error_enu_m, dtype=float)
    finite = np.all(np.isfinite(reported[:, :2]), axis=1) & np.all(
        np.isfinite(error[:, :2]), axis=1
    )
    fits = {}
    for code, name in QUALITY_NAMES.items():
        rows = (quality == code) & finite
        clip = WRONG_FIX_CLIP if code == FixQuality.RTK_FIXED else None
        fits[name] = fit_quality(reported[rows], error[rows], clip)
    return fits


def calibration_orchard(site: str = "alleys") -> OrchardConfig:
    """A calibration site (:data:`CALIBRATION_SITES`): six rows of 30 trees."""
    base = OrchardConfig(n_rows=6, trees_per_row=30).model_dump()
    for section, overrides in CALIBRATION_SITES[site].items():
        base[section] = {**base[section], **overrides}  # type: ignore[dict-item]
    return OrchardConfig.model_validate(base)


def _antenna_height_m() -> float:
    """The antenna phase centre's height on the robot at rest (the MJCF's site)."""
    model = mujoco.MjModel.from_xml_path(str(robot_xml_path()))
    return RIDE_HEIGHT_M + float(model.site("gnss_antenna").pos[2])


def _route_xy_m(lanes: list[np.ndarray]) -> np.ndarray:
    """(N, 2) every alley in turn, serpentine, joined straight across the headlands."""
    points = []
    for i, lane in enumerate(lanes):
        points.append(lane if i % 2 == 0 else lane[::-1])
    return np.concatenate(points)


class _Carried:
    """The antenna carried along a polyline at a constant speed (the reference's track)."""

    def __init__(self, route_xy_m: np.ndarray, speed_mps: float, height_m: float) -> None:
        steps = np.linalg.norm(np.diff(route_xy_m, axis=0), axis=1)
        self.arc_m = np.concatenate([[0.0], np.cumsum(steps)])
        self.route_xy_m = route_xy_m
        self.speed_mps = speed_mps
        self.height_m = height_m
        self.stamp_s = 0.0

    def site_poses(self, site_name: str, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The antenna's position at ``times_s`` (there and back, repeated)."""
        period = 2.0 * self.arc_m[-1]
        s = np.mod(self.speed_mps * np.atleast_1d(times_s), period)
        s = np.where(s > self.arc_m[-1], period - s, s)
        x = np.interp(s, self.arc_m, self.route_xy_m[:, 0])
        y = np.interp(s, self.arc_m, self.route_xy_m[:, 1])
        positions = np.column_stack([x, y, np.full_like(x, self.height_m)])
        return positions, np.repeat(np.eye(3)[None], len(positions), axis=0)


def calibration_session(
    seed: int, site: str = "alleys", duration_s: float = SESSION_S, speed_mps: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One session: (quality (N,), reported SD (N, 3), true error (N, 3)) of every fix.

    The receiver under the field profile (``realism.profile: field``, its defaults), its
    antenna carried along the alleys of the calibration site ``site`` at ``speed_mps``.
    """
    scenario = Scenario.model_validate(
        {
            "seed": seed,
            "orchard": calibration_orchard(site).model_dump(),
            "realism": {"profile": "field"},
        }
    )
    layout = make_layout(scenario.orchard, world_rng(seed))
    gnss = Gnss(
        scenario.sensors.gnss,
        scenario.orchard.canopy,
        SceneRaycaster(static_mesh(layout)),
        scenario.realism.active("gnss"),
    )
    track = _Carried(
        _route_xy_m([lane.points_xy_m for lane in layout.lanes]), speed_mps, _antenna_height_m()
    )
    rng = sensor_rng(seed, "gnss")
    gnss.reset(rng)
    quality, reported, error = [], [], []
    for k in range(1, round(duration_s * gnss.rate_hz) + 1):
        track.stamp_s = k / gnss.rate_hz
        fix = gnss.measure(track, rng)  # type: ignore[arg-type]
        quality.append(int(fix.quality))
        reported.append(fix.sigma_enu_m)
        error.append(gnss.last_error_enu_m.copy())
    return np.array(quality), np.array(reported), np.array(error)


Calibration = dict[str, QualityFit]
"""A fit per quality name (:func:`fit_receiver`)."""


def calibrate_receiver(
    sessions: tuple[tuple[str, int], ...] = CALIBRATION_SESSIONS, duration_s: float = SESSION_S
) -> tuple[Calibration, dict[tuple[str, int], Calibration]]:
    """The fit of every session of ``sessions`` pooled, and each session's alone."""
    data = {key: calibration_session(key[1], key[0], duration_s) for key in sessions}
    pooled = fit_receiver(*(np.concatenate(parts) for parts in zip(*data.values(), strict=True)))
    return pooled, {key: fit_receiver(*parts) for key, parts in data.items()}


TABLE_HEADER = "session,site,quality,fixes,scale,excess_scale,open_sd_m,max_excess,clipped_fraction"
"""First line of the table :func:`calibration_table` writes."""

_EARLIER_HEADERS = ("session,quality,fixes,scale,clipped_fraction",)
"""First lines of the tables earlier versions of this module wrote (replaceable too)."""


def calibration_table(pooled: Calibration, sessions: dict[tuple[str, int], Calibration]) -> str:
    """The CSV ``make calibrate-gnss`` writes: a row per session and quality, then pooled."""
    lines = [TABLE_HEADER]
    labelled = [*((f"{seed},{site}", fit) for (site, seed), fit in sessions.items())]
    for label, fits in [*labelled, ("pooled,all", pooled)]:
        for name in QUALITY_NAMES.values():
            f = fits[name]
            lines.append(
                f"{label},{name},{f.fixes},{f.scale:.4f},{f.excess_scale:.4f},"
                f"{f.open_sd_m:.5f},{f.max_excess:.4f},{f.clipped_fraction:.4f}"
            )
    return "\n".join(lines) + "\n"


def _refusal(out: Path) -> str | None:
    """Why ``out`` cannot take the table (checked before the sessions run), or None."""
    if not out.parent.is_dir():
        return f"{out.parent}: no such folder"
    if out.is_dir():
        return f"{out}: is a folder"
    if out.exists():
        try:
            with out.open(encoding="utf-8") as handle:
                first = handle.readline().strip()
        except (OSError, UnicodeDecodeError):
            first = ""
        if first not in (TABLE_HEADER, *_EARLIER_HEADERS):
            return f"{out}: not a calibration table written by this module; not replacing it"
    return None


def main(argv: list[str] | None = None) -> int:
    """``python -m orchard_sim.sensors.gnss_calibration OUT.csv``: run and write the table.

    Exit 2 with one line, before any session runs, for a wrong argument count, a folder
    that does not exist, or an ``OUT.csv`` that is something else than such a table.
    """
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m orchard_sim.sensors.gnss_calibration OUT.csv", file=sys.stderr)
        return 2
    out = Path(args[0])
    refusal = _refusal(out)
    if refusal is not None:
        print(f"gnss_calibration: error: {refusal}", file=sys.stderr)
        return 2
    pooled, sessions = calibrate_receiver()
    text = calibration_table(pooled, sessions)
    with atomic_file(out) as tmp:
        tmp.write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
