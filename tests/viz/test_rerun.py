"""A run recorded for Rerun holds every entity on the sim_time timeline (read back by Rerun)."""

from __future__ import annotations

from pathlib import Path

import pytest
import rerun.chunk as rc
from typer.testing import CliRunner

from orchard_sim.cli import app

runner = CliRunner()

SCENARIO = """name: recorded
orchard: {n_rows: 3, trees_per_row: 4}
route: {alleys: [0]}
sensors:
  camera: {enabled: true, rate_hz: 2.0, mount: left}
sim: {max_duration_s: 3.0}
nav: {localizer: oracle}
"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> dict[str, tuple[bool, set[str], int]]:
    folder = tmp_path_factory.mktemp("rerun")
    scenario = folder / "s.yaml"
    scenario.write_text(SCENARIO)
    rrd = folder / "run.rrd"
    result = runner.invoke(
        app, ["run", str(scenario), "--out", str(folder / "out"), "--rerun", str(rrd)]
    )
    assert result.exit_code == 0, result.output
    entities: dict[str, tuple[bool, set[str], int]] = {}
    for chunk in rc.RrdReader(str(rrd)).stream():
        static, timelines, rows = entities.get(chunk.entity_path, (True, set(), 0))
        entities[chunk.entity_path] = (
            static and chunk.is_static,
            timelines | set(chunk.timeline_names),
            rows + chunk.num_rows,
        )
    return entities


def test_the_static_scene_is_logged_once(recording) -> None:
    for path in ("/world/orchard", "/world/vector_map/alleys", "/world/vector_map/uturns"):
        static, _, _ = recording[path]
        assert static, path


def test_dynamic_entities_are_on_the_sim_time_timeline(recording) -> None:
    expected_rows = {
        "/world/truth": 100,  # 50 Hz for 3 s, at least
        "/world/estimate": 100,
        "/world/truth/lidar/points": 2,  # one scan in 20 (the default): 0.5 Hz
        "/world/gnss": 25,
        "/world/path": 1,
        "/world/truth/camera": 1,
        "/world/truth/camera/image": 2,  # a pinhole and an image per frame
        "/world/truth/camera/image/tags": 1,
        "/world/truth_trail/0": 25,  # 10 Hz
        "/errors/loc_lateral_cm": 25,
        "/errors/loc_along_track_cm": 25,
        "/errors/loc_heading_deg": 25,
        "/errors/tracking_lateral_cm": 25,
        "/state/speed_mps": 25,
        "/state/command_linear_mps": 25,
        "/state/command_angular_radps": 25,
        "/state/localizer_mode": 25,
        "/state/localizer_mode_changes": 1,
        "/state/gnss_quality": 25,
        "/metrics/tracking_lateral_mean": 1,
        "/metrics/rtf": 1,
    }
    for path, rows in expected_rows.items():
        assert path in recording, path
        static, timelines, n = recording[path]
        assert not static and "sim_time" in timelines, path
        assert n >= rows, (path, n)


def test_the_null_recorder_has_the_same_interface() -> None:
    import inspect

    from orchard_sim.viz.recorder import NullRecorder, RerunRecorder

    def public(cls: type) -> dict[str, inspect.Signature]:
        return {
            name: inspect.signature(member)
            for name, member in inspect.getmembers(cls, inspect.isfunction)
            if not name.startswith("_")
        }

    assert public(NullRecorder) == public(RerunRecorder)


def _recording(tmp_path: Path, lidar: str, seconds: float) -> tuple[float, dict[str, int]]:
    """MB of a camera-less run's recording, and its entities' dynamic rows."""
    folder = tmp_path / f"{lidar}-{seconds:g}"
    folder.mkdir()
    scenario = folder / "s.yaml"
    scenario.write_text(
        SCENARIO.replace("camera: {enabled: true, rate_hz: 2.0, mount: left}", "camera: {}")
        .replace("max_duration_s: 3.0", f"max_duration_s: {seconds}")
        .replace("trees_per_row: 4", "trees_per_row: 12")
    )
    rrd = folder / "run.rrd"
    result = runner.invoke(
        app,
        [
            "run", str(scenario), "--out", str(folder / "out"), "--rerun", str(rrd),
            "--rerun-lidar", lidar,
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    rows: dict[str, int] = {}
    for chunk in rc.RrdReader(str(rrd)).stream():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rrd.stat().st_size / 1e6, rows


def test_a_recording_stays_small_and_the_lidar_option_thins_it(tmp_path: Path) -> None:
    """Without the camera: under 10 MB per simulated minute by default (100 MB for 10 min),
    measured as the growth from a 10 s to a 30 s run (the orchard's mesh is logged once);
    every scan costs several times more; trails are logged as 10 s strips, not whole."""
    short, _ = _recording(tmp_path, "1-in-20", 10.0)
    long, rows = _recording(tmp_path, "1-in-20", 30.0)
    per_minute = (long - short) / (20.0 / 60.0)
    assert 0.5 < per_minute < 10.0, per_minute
    every, every_rows = _recording(tmp_path, "every", 10.0)
    off, off_rows = _recording(tmp_path, "off", 10.0)
    assert every - off > 10.0 * (short - off), (every, short, off)
    scans = "/world/truth/lidar/points"
    assert every_rows[scans] >= 95 and rows[scans] <= 16 and scans not in off_rows
    # 10 Hz trail points, each 10 s strip its own entity (each re-logged as it grows).
    assert {f"/world/truth_trail/{k}" for k in range(3)} <= set(rows)
    assert rows["/world/truth_trail/1"] >= 80  # ~10 Hz: the 50 Hz periods at >= 0.1 s


def test_a_bad_lidar_option_exits_2_naming_it(tmp_path: Path) -> None:
    scenario = tmp_path / "s.yaml"
    scenario.write_text(SCENARIO)
    result = runner.invoke(
        app,
        [
            "run",
            str(scenario),
            "--out",
            str(tmp_path / "out"),
            "--rerun",
            str(tmp_path / "r.rrd"),
            "--rerun-lidar",
            "half",
        ],
    )
    assert result.exit_code == 2
    assert "--rerun-lidar 'half'" in result.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "r.rrd").exists()


def test_lidar_points_can_be_coloured_by_intensity(tmp_path: Path) -> None:
    """With the field LiDAR and ``--rerun-lidar-colour intensity``: every logged point's
    colour is the turbo colour of an intensity, and the scan's colours vary (they are not
    the class colours, which are a handful)."""
    import numpy as np

    from orchard_sim.viz.recorder import INTENSITY_RGB

    scenario = tmp_path / "s.yaml"
    scenario.write_text(SCENARIO + "realism: {profile: field}\n")
    rrd = tmp_path / "r.rrd"
    result = runner.invoke(
        app,
        [
            "run", str(scenario), "--out", str(tmp_path / "out"), "--rerun", str(rrd),
            "--rerun-lidar", "every", "--rerun-lidar-colour", "intensity",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    colours = []
    for chunk in rc.RrdReader(str(rrd)).stream():
        if chunk.entity_path != "/world/truth/lidar/points" or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        (name,) = [n for n in batch.schema.names if n.endswith("colors")]
        for row in batch.column(name).to_pylist():
            colours += row
    packed = np.array(colours, dtype=np.uint64)  # 0xRRGGBBAA
    rgb = np.column_stack([(packed >> s) & 0xFF for s in (24, 16, 8)]).astype(np.uint8)
    lut = {tuple(c) for c in INTENSITY_RGB}
    assert len(rgb) > 10_000
    assert all(tuple(c) in lut for c in rgb[:: max(1, len(rgb) // 2000)])
    assert len({tuple(c) for c in rgb}) > 20


def test_a_bad_lidar_colour_exits_2_naming_it(tmp_path: Path) -> None:
    scenario = tmp_path / "s.yaml"
    scenario.write_text(SCENARIO)
    result = runner.invoke(
        app,
        [
            "run", str(scenario), "--out", str(tmp_path / "out"), "--rerun",
            str(tmp_path / "r.rrd"), "--rerun-lidar-colour", "rainbow",
        ],
    )  # fmt: skip
    assert result.exit_code == 2
    assert "--rerun-lidar-colour" in result.output and "rainbow" in result.output
    assert not (tmp_path / "out").exists()
