"""Survey export and import: the round trip gives the same orchard; bad files fail clearly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orchard_sim.world import make_layout
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.survey import (
    SurveyError,
    export_survey,
    layout_from_survey,
    surveyed_tag_map,
)
from tests.conftest import small_orchard
from tests.world.test_layout import arrays


@pytest.mark.parametrize(
    "overrides",
    [
        {"missing_tree_probability": 0.2},
        {"row_curvature_per_m": 0.008, "row_heading_deg": -20.0, "terrain": {"roughness_m": 0.03}},
    ],
)
def test_export_import_round_trip_gives_the_same_layout(tmp_path: Path, overrides: dict) -> None:
    cfg = small_orchard(**overrides)
    original = generate_layout(cfg, np.random.default_rng(9))
    path = tmp_path / "trees.csv"
    export_survey(original, path)
    again = layout_from_survey(cfg, path, np.random.default_rng(9))
    assert again.n_trees == original.n_trees
    np.testing.assert_array_equal(again.planted.tree_row, original.planted.tree_row)
    np.testing.assert_array_equal(again.planted.tree_index, original.planted.tree_index)
    for a, b in zip(arrays(original), arrays(again), strict=True):
        # Positions are written to the micrometre.
        np.testing.assert_allclose(a, b, atol=2e-6)


def test_scenario_survey_path_builds_from_the_survey(tmp_path: Path) -> None:
    cfg = small_orchard()
    original = generate_layout(cfg, np.random.default_rng(0))
    path = tmp_path / "trees.csv"
    export_survey(original, path)
    lines = path.read_text().splitlines()
    # Remove one surveyed tree: the twin has one tree fewer, the rest unchanged.
    kept = [line for line in lines if not line.startswith("tree,1,3,")]
    assert len(kept) == len(lines) - 1
    path.write_text("\n".join(kept) + "\n")
    twin = make_layout(cfg.model_copy(update={"survey_path": path}), np.random.default_rng(0))
    assert twin.n_trees == original.n_trees - 1
    np.testing.assert_allclose(twin.post_base_xyz_m, original.post_base_xyz_m, atol=2e-6)


def test_a_minimal_survey_needs_only_positions(tmp_path: Path) -> None:
    path = tmp_path / "field.csv"
    rows = ["kind,row,index,x_m,y_m"]
    for row in range(3):
        for i in range(6):
            rows.append(f"tree,{row},{i},{3.0 * i:.1f},{6.0 * row:.1f}")
        rows += [f"post,{row},0,-1.5,{6.0 * row}", f"post,{row},1,16.5,{6.0 * row}"]
    path.write_text("\n".join(rows) + "\n")
    layout = layout_from_survey(small_orchard(), path, np.random.default_rng(0))
    assert layout.n_trees == 18
    np.testing.assert_allclose(layout.planted.tree_height_m, 3.0)
    np.testing.assert_allclose(np.degrees(layout.planted.tree_leader_angle_rad), 30.0)
    np.testing.assert_allclose(layout.lanes[1].points_xy_m[:, 1], 9.0, atol=1e-9)


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        ("tree,0,0,abc,0\n", ":2: x_m = 'abc': must be a number"),
        ("shrub,0,0,0,0\n", ":2: kind = 'shrub'"),
        ("tree,-1,0,0,0\n", ":2: row = '-1': must be >= 0"),
        ("post,0,0,0,0\n", "row 0 has fewer than two posts"),
        ("tree,0,0,0,nan\n", ":2: y_m = 'nan': must be finite"),
    ],
)
def test_bad_surveys_name_line_and_field(tmp_path: Path, body: str, fragment: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("kind,row,index,x_m,y_m\n" + body)
    with pytest.raises(SurveyError) as caught:
        layout_from_survey(small_orchard(), path, np.random.default_rng(0))
    assert fragment in str(caught.value)
    assert str(path) in str(caught.value)


def test_missing_columns_and_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("kind,row,x_m\n")
    with pytest.raises(SurveyError, match="missing column"):
        layout_from_survey(small_orchard(), path, np.random.default_rng(0))
    with pytest.raises(SurveyError, match="cannot read"):
        layout_from_survey(small_orchard(), tmp_path / "none.csv", np.random.default_rng(0))


def test_the_tag_map_carries_survey_error_not_the_truth() -> None:
    layout = generate_layout(
        small_orchard(n_rows=6, trees_per_row=30, tags={"survey_error_m": 0.02}),
        np.random.default_rng(0),
    )
    tag_map = surveyed_tag_map(layout, np.random.default_rng(1))
    np.testing.assert_array_equal(tag_map.tag_id, layout.tags.tag_id)
    error = tag_map.centre_xyz_m - layout.tags.centre_xyz_m
    # 216 tags x 3 axes: the SD is within 10 % of the configured 2 cm.
    assert error.std() == pytest.approx(0.02, rel=0.1)
    assert np.abs(error.mean(axis=0)).max() < 0.005
    np.testing.assert_allclose(np.linalg.norm(tag_map.normal_xy, axis=1), 1.0)
    assert tag_map.size_m == pytest.approx(0.16) and tag_map.family == "tag36h11"
