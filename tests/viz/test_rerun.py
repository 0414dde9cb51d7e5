"""A run recorded for Rerun holds every entity on the sim_time timeline (read back by Rerun)."""

from __future__ import annotations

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
        "/world/truth/lidar/points": 25,  # 10 Hz
        "/world/gnss": 25,
        "/world/path": 1,
        "/camera/image": 1,
        "/camera/tags": 1,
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
