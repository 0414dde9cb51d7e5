"""Camera frame rate and whole-loop real-time factor in a 400-tree orchard.

- One 1280x720 frame in the fast render profile: >= 10 frames/s on one core (issue 3).
- The whole closed loop (physics; LiDAR 10 Hz, IMU 200 Hz, GNSS 10 Hz, wheel encoders 50 Hz;
  the navigation stack: localizer, planner, pure pursuit), field realism, one alley, 20 s
  simulated. Issue 14's bars: RTF >= 6 with ``gnss_ins_ekf`` and >= 4 with ``ndt`` without
  the camera, >= 2 with the camera at 10 Hz (``gnss_ins_ekf``). NDT's prior map is built
  by ``simulate`` (or found in the cache); the wall time includes neither.
- Mapping >= 3x real time (issue 14): the mapping drive of that map (GNSS/INS) with the NDT
  mapper riding along, as ``orchard-sim map`` drives it; and a 120 s drive over four alleys,
  whose rate must not fall with the map's growth.
- Field realism costs at most 15 % of the whole-loop RTF (issue 10): the ideal and field
  profiles on the same run, interleaved in one process, the ratio of their median RTFs;
  the ideal robot believes its ideal receiver (:data:`IDEAL_RECEIVER_BELIEF`), so both
  drive the alley rather than one of them standing.

    .venv/bin/python benchmarks/bench_loop.py
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from nav_stack.mapping.ndt_mapping import NdtMapper
from orchard_sim.config import Scenario
from orchard_sim.harness.closed_loop import RunResult, drive_closed_loop
from orchard_sim.harness.prior_map import mapping_scenario, riding_ndt_mapper
from orchard_sim.harness.run import simulate
from orchard_sim.sensors.base import SensorContext
from orchard_sim.sensors.camera import Camera
from orchard_sim.world.build import build_model
from orchard_sim.world.layout import generate_layout

ORCHARD = {"n_rows": 10, "trees_per_row": 40}


def render_rate(profile: str) -> tuple[float, int]:
    scenario = Scenario.model_validate(
        {
            "orchard": ORCHARD,
            # The left camera sees the tags beside it; the front one sees them edge-on, and
            # frames with no decodable tag in view are skipped, not rendered.
            "sensors": {"camera": {"enabled": True, "render_profile": profile, "mount": "left"}},
        }
    )
    layout = generate_layout(scenario.orchard, np.random.default_rng(0))
    lane = layout.lanes[4]
    model = build_model(
        layout, scenario.robot, (*lane.points_xy_m[10], 0.0), render_profile=profile
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    context = SensorContext(model, data, 0.002)
    camera = Camera(scenario.sensors.camera, model, data, layout)
    rng = np.random.default_rng(0)
    times = []
    try:
        for i in range(20):
            data.qpos[0] = lane.points_xy_m[10 + 4 * i, 0]
            mujoco.mj_forward(model, data)
            context.reset(0.0)
            t = time.perf_counter()
            frame = camera.measure(context, rng)
            if frame is not None:
                times.append(time.perf_counter() - t)
    finally:
        camera.close()
    assert len(times) >= 10, f"only {len(times)} of 20 frames rendered"
    return 1.0 / float(np.median(times[2:])), model.ngeom


IDEAL_RECEIVER_BELIEF = {
    "gnss_sigma_scale": 1.0,
    "gnss_float_sigma_scale": 1.0,
    "gnss_single_sigma_scale": 1.0,
    "gnss_excess_scale": 0.0,
    "gnss_float_excess_scale": 0.0,
    "gnss_single_excess_scale": 0.0,
}
"""Under ``ideal`` the receiver reports its true SD: a robot that believed the field
receiver's calibration there would state float fixes at twice their error and stand waiting
for RTK (measured 2026-12-24: the ideal robot drove 6.4 m of the 20 s where the field
one drove 18.5 m)."""


REALISM_ROUNDS = 5
"""Interleaved ideal / field pairs behind the realism cost: on a shared host the medians of
three pairs said 8.7 % in one run and 37.5 % in the next, with the same code (2026-12-24)."""


def _believed(realism: str) -> dict[str, float]:
    """The localizer's receiver belief for ``realism`` (the README's debugging advice)."""
    return IDEAL_RECEIVER_BELIEF if realism == "ideal" else {}


def loop_scenario(camera: bool, realism: str = "field", localizer: str = "gnss_ins_ekf"):
    return Scenario.model_validate(
        {
            "orchard": ORCHARD,
            "route": {"alleys": [4]},
            "sim": {"max_duration_s": 20.0},
            "sensors": {"camera": {"enabled": camera}},
            "nav": {"localizer": localizer, "localizer_params": _believed(realism)},
            # Field without the receiver's power-on wait, so both profiles drive the same
            # 20 s (standing through the wait would compare a parked robot with a moving one).
            "realism": {
                "profile": realism,
                "gnss": {"time_to_first_fix_s": 0.0, "rtk_convergence_s": 0.0},
            },
        }
    )


def loop_rtf(camera: bool, realism: str = "field", localizer: str = "gnss_ins_ekf"):
    result = simulate(loop_scenario(camera, realism, localizer))
    return result.metrics["rtf"].value, {k: v.value for k, v in result.metrics.items()}


LONG_MAPPING = {"route": {"alleys": [2, 3, 4, 5]}, "sim": {"max_duration_s": 120.0}}
"""A longer mapping drive (four alleys, 120 s): the mapper's cost must not grow with its map
(before its map was updated only where sweeps land, this drive ran at 1.54x and its last
update took 360 ms; 2026-12-25)."""


def mapping_drive(changes: dict | None = None) -> tuple[RunResult, NdtMapper, float]:
    """The mapping drive of NDT's prior map, the NDT mapper riding along (not written).

    Args:
        changes: Scenario sections replacing the loop scenario's (e.g. :data:`LONG_MAPPING`).

    Returns:
        The drive, its mapper and the drive's wall time (s, with the build).
    """
    base = loop_scenario(False, localizer="ndt")
    scenario = base.model_validate({**base.model_dump(), **(changes or {})})
    drive = mapping_scenario(scenario)
    mappers: list[NdtMapper] = []

    def rider(nav):
        mappers.append(riding_ndt_mapper(nav, drive))
        return mappers[-1]

    t = time.perf_counter()
    result = drive_closed_loop(drive, observers=[rider])
    return result, mappers[-1], time.perf_counter() - t


def mapping_rtf(changes: dict | None = None) -> str:
    """:func:`mapping_drive`'s real-time factor against issue 14's bar."""
    result, mapper, wall = mapping_drive(changes)
    rtf = result.metrics["rtf"].value
    return (
        f"NDT mapping drive (GNSS/INS, NDT mapper riding along, "
        f"{result.metrics['distance_driven_m'].value:.0f} m, "
        f"{len(mapper.map)} map points): RTF {rtf:4.1f} "
        f"[bar >= 3: {'ok' if rtf >= 3 else 'MISSED'}] ({wall:.1f} s wall incl. build)"
    )


def main() -> None:
    for profile in ("fast", "quality"):
        fps, ngeom = render_rate(profile)
        bar = " [bar >= 10: " + ("ok" if fps >= 10 else "MISSED") + "]" if profile == "fast" else ""
        print(f"render 1280x720 {profile:>7}: {fps:5.1f} frames/s ({ngeom} geoms){bar}")
    print(mapping_rtf())
    print(mapping_rtf(LONG_MAPPING))
    for camera, localizer, bar in (
        (False, "gnss_ins_ekf", 6.0),
        (False, "ndt", 4.0),
        (True, "gnss_ins_ekf", 2.0),
    ):
        t = time.perf_counter()
        rtf, metrics = loop_rtf(camera, localizer=localizer)
        wall = time.perf_counter() - t
        extra = f", camera frames {metrics.get('camera_messages', 0):.0f}" if camera else ""
        print(
            f"whole loop, 400 trees, field, {localizer:>12}, camera {'on ' if camera else 'off'}: "
            f"RTF {rtf:4.1f} [bar >= {bar}: {'ok' if rtf >= bar else 'MISSED'}] "
            f"(20 s simulated, {wall:.1f} s wall incl. build{extra})"
        )
    rtfs: dict[str, list[float]] = {"ideal": [], "field": []}
    distance: dict[str, float] = {}
    for _ in range(REALISM_ROUNDS):
        for profile in rtfs:
            rtf, metrics = loop_rtf(False, profile)
            rtfs[profile].append(rtf)
            distance[profile] = metrics["distance_driven_m"]
    ideal, field = (float(np.median(rtfs[p])) for p in ("ideal", "field"))
    cost = 1.0 - field / ideal
    pairs = [100.0 * (1.0 - f / i) for i, f in zip(rtfs["ideal"], rtfs["field"], strict=True)]
    print(
        f"whole loop, 400 trees, realism ideal RTF {ideal:4.2f}, field RTF {field:4.2f}: "
        f"field costs {100 * cost:.1f} % [bar <= 15 %: {'ok' if cost <= 0.15 else 'MISSED'}] "
        f"(medians of {REALISM_ROUNDS} interleaved runs each, one pair's cost "
        f"{min(pairs):.0f}-{max(pairs):.0f} %; driven {distance['ideal']:.1f} m / "
        f"{distance['field']:.1f} m)"
    )


if __name__ == "__main__":
    main()
