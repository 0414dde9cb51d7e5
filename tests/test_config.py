"""Scenario validation: good files load, each kind of bad file is one clear line."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchard_sim.config import Scenario, ScenarioError, load_scenario, scenario_to_yaml

REPO = Path(__file__).resolve().parents[1]


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    return path


def test_demo_scenario_loads_with_defaults() -> None:
    scenario = load_scenario(REPO / "scenarios" / "demo.yaml")
    assert scenario.orchard.n_rows == 3
    assert scenario.orchard.row_spacing_m == pytest.approx(6.0)
    assert scenario.orchard.tree_spacing_m == pytest.approx(3.0)
    assert scenario.sim.physics_steps_per_control == 10


def test_seed_override_replaces_the_file_seed(tmp_path: Path) -> None:
    path = write(tmp_path, "seed: 3\n")
    assert load_scenario(path).seed == 3
    assert load_scenario(path, seed=11).seed == 11


def test_resolved_yaml_round_trips(tmp_path: Path) -> None:
    scenario = load_scenario(REPO / "scenarios" / "demo.yaml")
    again = load_scenario(write(tmp_path, scenario_to_yaml(scenario)))
    assert again == scenario


@pytest.mark.parametrize(
    ("text", "field", "value_fragment"),
    [
        ("orchard:\n  n_rowz: 3\n", "orchard.n_rowz", "3"),
        ("orchard:\n  n_rows: three\n", "orchard.n_rows", "'three'"),
        ("orchard:\n  row_spacing_m: -6.0\n", "orchard.row_spacing_m", "-6.0"),
        ("orchard:\n  tree_spacing_m: 0\n", "orchard.tree_spacing_m", "0"),
        ("sim:\n  physics_step_s: 0.002\n  control_rate_hz: 30\n", "sim.control_rate_hz", "30"),
        ("robot:\n  speed_mps: 2.5\n", "robot.speed_mps", "2.5"),
        ("orchard:\n  canopy:\n    porosity: 1.5\n", "orchard.canopy.porosity", "1.5"),
        ("route:\n  alleys: [0, 7]\n", "route", "alley 7"),
        ("orchard:\n  n_rows: 30\nroute:\n  alleys: [3, 14]\n", "route", "3 and 14 are 11 apart"),
        ("sim:\n  physics_tiling: always\n", "sim.physics_tiling", "'always'"),
        ("nav:\n  localizer: nope\n", "nav.localizer", "'nope'"),
        ("nav:\n  controller_params: {speed: 2}\n", "nav.controller_params", "'speed'"),
        (
            "orchard:\n  trellis:\n    wire_heights_m: [0.5]\n",
            "orchard.trellis.wire_heights_m",
            "0.5",
        ),
    ],
)
def test_bad_scenarios_name_the_field(
    tmp_path: Path, text: str, field: str, value_fragment: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert field in message
    assert value_fragment in message


@pytest.mark.parametrize(
    ("text", "field", "reason"),
    [
        ('robot:\n  speed_mps: "1.0"\n', "robot.speed_mps = '1.0'", "not a string"),
        ("seed: true\n", "seed = True", "not true or false"),
        ("orchard:\n  n_rows: '3'\n", "orchard.n_rows = '3'", "not a string"),
        ("sensors:\n  lidar:\n    enabled: 1\n", "sensors.lidar.enabled = 1", "true or false"),
        (
            "sensors:\n  imu:\n    magnetic_field_enu_t: [0.0, '2e-5', 0.0]\n",
            "sensors.imu.magnetic_field_enu_t",
            "not a string",
        ),
        (
            "faults:\n  - {kind: kidnap, start_s: '3', offset_m: [1, 0]}\n",
            "faults.0.kidnap.start_s = '3'",
            "not a string",
        ),
    ],
)
def test_numbers_and_booleans_must_be_given_as_such(
    tmp_path: Path, text: str, field: str, reason: str
) -> None:
    # Pydantic's lax mode would take them; the schema is strict (issue 17).
    with pytest.raises(ScenarioError) as caught:
        load_scenario(write(tmp_path, text))
    message = str(caught.value)
    assert "\n" not in message
    assert f"{field}" in message and reason in message
    # An int for a float and a string where a string may go are still fine.
    load_scenario(write(tmp_path, "robot:\n  speed_mps: 1\nnav:\n  localizer_params: {}\n"))


def test_unknown_field_is_called_unknown(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="unknown field"):
        load_scenario(write(tmp_path, "robot:\n  wings: 2\n"))


def test_not_yaml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="not valid YAML at line"):
        load_scenario(write(tmp_path, "orchard: [1, 2\n"))
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "absent.yaml")


def test_configs_are_frozen() -> None:
    scenario = Scenario()
    with pytest.raises(Exception, match="frozen"):
        scenario.orchard.n_rows = 9  # type: ignore[misc]


def test_the_shipped_block_is_twenty_hectares_and_tiled() -> None:
    from orchard_sim.world.tiling import AUTO_TREES

    scenario = load_scenario(REPO / "scenarios" / "scale" / "block_20ha.yaml")
    orchard = scenario.orchard
    trees = orchard.n_rows * orchard.trees_per_row
    area_ha = orchard.n_rows * orchard.row_spacing_m * trees / orchard.n_rows
    area_ha *= orchard.tree_spacing_m / 1e4
    assert trees == 10_800
    assert area_ha == pytest.approx(19.4, abs=0.1)
    assert scenario.sim.physics_tiling == "auto" and trees > AUTO_TREES
    assert not orchard.tags.enabled
