"""How optimistic the GNSS receiver is, by fix quality: the calibration the robot believes.

A receiver reports an SD with each fix that leaves out much of its error (multipath, the
wander of a float solution, reflections off trunks), and by how much depends on the
solution. A field team measures that once, by carrying the receiver through the
conditions the robot works in (the headlands and the alleys under the canopy) beside a
reference that knows where the antenna is to millimetres (a robotic total station tracking
a prism on the antenna pole), and gives the robot's filters a factor per fix quality: the
RMS over the session's fixes of the error over the reported SD, per horizontal axis. The
filters state the reported SD times it (``gnss_sigma_scale``, ``gnss_float_sigma_scale``,
``gnss_single_sigma_scale`` of :class:`nav_stack.localization.gnss_ins_ekf.GnssInsEkf`),
never a parameter of the receiver model.

An RTK fixed solution's error is two things: the correct-integer solution's centimetres,
and now and then a wrong integer fix (decimetres, while reporting a centimetre) that the
filters' gates exist to refuse; its factor is the RMS of the fixes within
``WRONG_FIX_CLIP`` of it (iterated: the 99.9 % two-sided point of a Gaussian), and the share
beyond is reported beside it. A float or standalone solution's tail (reflections, the
float's wander) is its accuracy: the RMS of all its fixes.

:func:`calibration_session` is that session here: the simulated receiver under the field
profile, its antenna carried at walking pace along every alley of a calibration orchard and
straight across the headlands between them, there and back, sampled at its rate. Its seeds
(``CALIBRATION_SEEDS``) are no scenario's: the shipped scenarios never see the session's
sky or its noise draws. ``make calibrate-gnss`` runs the sessions and writes
``scenarios/calibration/gnss_receiver.csv``, whose pooled row the filters' defaults are.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from nav_stack.atomic_io import atomic_file
from nav_stack.messages import FixQuality
from orchard_sim.config import OrchardConfig, Scenario
from orchard_sim.robot.scout import RIDE_HEIGHT_M, robot_xml_path
from orchard_sim.seeding import sensor_rng, world_rng
from orchard_sim.sensors.gnss import Gnss
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.world import make_layout
from orchard_sim.world.mesh import static_mesh

CALIBRATION_SEEDS = (9001, 9002, 9003, 9004, 9005)
"""Seeds of the calibration sessions (orchard, sky, receiver noise): no scenario's."""

SESSION_S = 1200.0
"""Length of one session (ten correlation times of the fixed solution's error)."""

WRONG_FIX_CLIP = 3.29
"""RTK fixed fixes beyond this many of the factor are wrong fixes, not noise (module doc)."""

QUALITY_NAMES = {
    FixQuality.RTK_FIXED: "fixed",
    FixQuality.RTK_FLOAT: "float",
    FixQuality.SINGLE: "single",
}
"""The fix qualities a scale is fitted for (DGPS fixes count as standalone)."""


@dataclass(frozen=True)
class ReceiverScales:
    """Per fix quality (``fixed``, ``float``, ``single``): the fitted factors.

    Attributes:
        scale: Reported-SD factor (module docstring).
        fixes: How many fixes each was fitted on.
        clipped_fraction: Share of the quality's per-axis ratios left out as wrong fixes (RTK
            fixed only; 0 for the others).
    """

    scale: dict[str, float]
    fixes: dict[str, int]
    clipped_fraction: dict[str, float]


def _clipped_rms(ratio: np.ndarray, clip: float) -> tuple[float, float]:
    """RMS of ``ratio`` within ``clip`` of itself (iterated); and the share left out."""
    rms = float(np.sqrt(np.mean(ratio**2)))
    inside = np.ones(len(ratio), dtype=bool)
    for _ in range(100):
        inside = np.abs(ratio) <= clip * rms
        settled = float(np.sqrt(np.mean(ratio[inside] ** 2)))
        if abs(settled - rms) <= 1e-12 * rms:
            break
        rms = settled
    return rms, float(1.0 - inside.mean())


def sigma_scales(
    quality: np.ndarray, reported_sd_m: np.ndarray, error_enu_m: np.ndarray
) -> ReceiverScales:
    """Fit the factors from a session's fixes (module docstring).

    Args:
        quality: (N,) each fix's :class:`FixQuality` (DGPS counts as standalone; fixes
            without a solution are left out).
        reported_sd_m: (N, 3) the SD each fix reported (east, north, up).
        error_enu_m: (N, 3) each fix's true error against the reference.
    """
    quality = np.asarray(quality, dtype=int)
    quality = np.where(quality == FixQuality.DGPS, int(FixQuality.SINGLE), quality)
    ratio = np.asarray(error_enu_m)[:, :2] / np.asarray(reported_sd_m)[:, :2]
    scale, fixes, clipped = {}, {}, {}
    for code, name in QUALITY_NAMES.items():
        rows = (quality == code) & np.all(np.isfinite(ratio), axis=1)
        fixes[name] = int(rows.sum())
        clipped[name] = 0.0
        if not rows.any():
            scale[name] = float("nan")
        elif code == FixQuality.RTK_FIXED:
            scale[name], clipped[name] = _clipped_rms(ratio[rows].ravel(), WRONG_FIX_CLIP)
        else:
            scale[name] = float(np.sqrt(np.mean(ratio[rows] ** 2)))
    return ReceiverScales(scale, fixes, clipped)


def calibration_orchard() -> OrchardConfig:
    """The calibration site: the default orchard (a full canopy), six rows of 30 trees."""
    return OrchardConfig(n_rows=6, trees_per_row=30)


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
    seed: int, duration_s: float = SESSION_S, speed_mps: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One session: (quality (N,), reported SD (N, 3), true error (N, 3)) of every fix.

    The receiver under the field profile (``realism.profile: field``, its defaults), its
    antenna carried along the calibration orchard's alleys at ``speed_mps``.
    """
    scenario = Scenario.model_validate(
        {
            "seed": seed,
            "orchard": calibration_orchard().model_dump(),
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


def calibrate_receiver(
    seeds: tuple[int, ...] = CALIBRATION_SEEDS, duration_s: float = SESSION_S
) -> tuple[ReceiverScales, dict[int, ReceiverScales]]:
    """The factors from every session of ``seeds`` pooled, and each session's alone."""
    sessions = {seed: calibration_session(seed, duration_s) for seed in seeds}
    pooled = sigma_scales(
        *(np.concatenate(parts) for parts in zip(*sessions.values(), strict=True))
    )
    return pooled, {seed: sigma_scales(*parts) for seed, parts in sessions.items()}


TABLE_HEADER = "session,quality,fixes,scale,clipped_fraction"
"""First line of the table :func:`calibration_table` writes."""


def calibration_table(pooled: ReceiverScales, sessions: dict[int, ReceiverScales]) -> str:
    """The CSV ``make calibrate-gnss`` writes: a row per session and quality, then pooled."""
    lines = [TABLE_HEADER]
    for label, result in [*((str(seed), r) for seed, r in sessions.items()), ("pooled", pooled)]:
        for name in QUALITY_NAMES.values():
            lines.append(
                f"{label},{name},{result.fixes[name]},{result.scale[name]:.4f},"
                f"{result.clipped_fraction[name]:.4f}"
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
        if first != TABLE_HEADER:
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
