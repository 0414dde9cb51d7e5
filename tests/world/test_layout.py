"""Layout generation: deterministic, and the geometry the config asks for."""

from __future__ import annotations

import numpy as np
import pytest

from orchard_sim.world.layout import OrchardLayout, generate_layout
from tests.conftest import small_orchard


def arrays(layout: OrchardLayout) -> list[np.ndarray]:
    return [
        layout.tree_base_xyz_m,
        layout.planted.tree_height_m,
        layout.planted.tree_leader_angle_rad,
        layout.post_base_xyz_m,
        layout.wires.start_xyz_m,
        layout.tags.centre_xyz_m,
        layout.canopy.centre_xyz_m,
        layout.canopy.radii_m,
        layout.terrain.heights_m,
        *[lane.points_xy_m for lane in layout.lanes],
    ]


def test_same_seed_same_layout_different_seed_different() -> None:
    cfg = small_orchard(missing_tree_probability=0.1, terrain={"roughness_m": 0.03})
    a = generate_layout(cfg, np.random.default_rng(5))
    b = generate_layout(cfg, np.random.default_rng(5))
    c = generate_layout(cfg, np.random.default_rng(6))
    for x, y in zip(arrays(a), arrays(b), strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.canopy.centre_xyz_m[:10], c.canopy.centre_xyz_m[:10])
    assert not np.array_equal(a.tree_base_xyz_m[:3], c.tree_base_xyz_m[:3])


def test_rows_and_trees_are_spaced_as_configured() -> None:
    cfg = small_orchard(n_rows=4, trees_per_row=10, position_jitter_m=0.0)
    layout = generate_layout(cfg, np.random.default_rng(0))
    xy = layout.planted.tree_xy_m.reshape(4, 10, 2)
    np.testing.assert_allclose(np.diff(xy[:, :, 0], axis=1), 3.0, atol=1e-9)
    np.testing.assert_allclose(np.diff(xy[:, :, 1], axis=0), 6.0, atol=1e-9)
    assert layout.n_trees == 40 and layout.n_rows == 4
    assert len(layout.lanes) == 3


def test_jitter_has_the_configured_spread() -> None:
    cfg = small_orchard(n_rows=10, trees_per_row=50, position_jitter_m=0.05)
    layout = generate_layout(cfg, np.random.default_rng(1))
    nominal_y = layout.planted.tree_row * 6.0
    # 500 samples: the SD estimate is within ~10 % of 5 cm with high probability.
    assert np.std(layout.planted.tree_xy_m[:, 1] - nominal_y) == pytest.approx(0.05, rel=0.1)


def test_missing_trees_match_the_probability_over_seeds() -> None:
    cfg = small_orchard(n_rows=10, trees_per_row=40, missing_tree_probability=0.2)
    fractions = [
        1 - generate_layout(cfg, np.random.default_rng(seed)).n_trees / 400 for seed in range(5)
    ]
    # 2000 Bernoulli(0.2) draws: SD of the mean fraction is 0.009.
    assert np.mean(fractions) == pytest.approx(0.2, abs=0.03)


def test_trees_are_y_trained_with_leaders_along_the_trellis_angle(
    small_layout: OrchardLayout,
) -> None:
    angles = np.degrees(small_layout.planted.tree_leader_angle_rad)
    assert angles.mean() == pytest.approx(30.0, abs=1.0)
    assert angles.std() == pytest.approx(2.0, abs=0.8)
    heights = small_layout.planted.tree_height_m
    assert heights.mean() == pytest.approx(3.0, abs=0.1)
    # Canopy clusters hang on both sides of the row, above the start height, below the tips.
    canopy = small_layout.canopy
    lateral = canopy.centre_xyz_m[:, 1] - small_layout.tree_base_xyz_m[canopy.tree, 1]
    assert (lateral > 0.3).mean() > 0.35 and (lateral < -0.3).mean() > 0.35
    assert canopy.centre_xyz_m[:, 2].min() > 0.7
    assert canopy.centre_xyz_m[:, 2].max() < 3.6


def test_wires_follow_the_arms_of_the_y(small_layout: OrchardLayout) -> None:
    wires = small_layout.wires
    row_y = wires.row * 6.0
    offsets = np.abs(wires.start_xyz_m[:, 1] - row_y)
    expected = (wires.height_m - 0.8) * np.tan(np.radians(30.0))
    np.testing.assert_allclose(offsets, expected, atol=1e-9)
    assert set(np.round(wires.height_m, 3)) == {1.2, 1.8, 2.4}


def distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("nsk,sk->ns", points[:, None] - a[None], ab) / (ab * ab).sum(1), 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - closest, axis=2).min(axis=1)


@pytest.mark.parametrize("curvature", [0.0, 0.01])
def test_lanes_lie_midway_between_rows_straight_and_curved(curvature: float) -> None:
    cfg = small_orchard(
        n_rows=4, trees_per_row=20, row_curvature_per_m=curvature, position_jitter_m=0.0
    )
    layout = generate_layout(cfg, np.random.default_rng(0))
    posts = layout.post_base_xyz_m[:, :2]
    for lane in layout.lanes:
        for row in (lane.alley, lane.alley + 1):
            line = posts[layout.planted.post_row == row]
            # Half the row spacing; curved rows are chords between posts 9 m apart, whose
            # sagitta at a 100 m radius is 9^2 / (8 * 100) = 0.10 m.
            np.testing.assert_allclose(distance_to_polyline(lane.points_xy_m, line), 3.0, atol=0.11)
    if curvature:
        lane = layout.lanes[1]
        # Alley 1 is 9 m left of row 0's reference arc: radius 100 - 9 m.
        assert np.median(lane.curvature_per_m) == pytest.approx(
            curvature / (1 - curvature * 9.0), rel=0.1
        )
        assert lane.heading_rad[-1] - lane.heading_rad[0] > 0.3


def test_row_heading_rotates_the_whole_orchard() -> None:
    straight = generate_layout(small_orchard(position_jitter_m=0.0), np.random.default_rng(0))
    turned = generate_layout(
        small_orchard(position_jitter_m=0.0, row_heading_deg=90.0), np.random.default_rng(0)
    )
    rotated = straight.planted.tree_xy_m @ np.array([[0.0, 1.0], [-1.0, 0.0]])
    np.testing.assert_allclose(turned.planted.tree_xy_m, rotated, atol=1e-9)
    assert turned.lanes[0].heading_rad[0] == pytest.approx(np.pi / 2)


def test_tags_face_the_alleys_in_pairs(small_layout: OrchardLayout) -> None:
    tags = small_layout.tags
    assert len(tags.tag_id) == 2 * len(small_layout.bracket_base_xyz_m)
    np.testing.assert_allclose(tags.normal_xy[0::2], -tags.normal_xy[1::2])
    np.testing.assert_allclose(np.abs(tags.normal_xy[:, 1]), 1.0, atol=1e-9)
    assert np.unique(tags.tag_id).size == tags.tag_id.size
    np.testing.assert_allclose(tags.centre_xyz_m[:, 2], 1.0, atol=1e-9)


def test_headlands_extend_beyond_both_row_ends(small_layout: OrchardLayout) -> None:
    start, end = small_layout.headlands
    assert start.polygon_xy_m[:, 0].min() == pytest.approx(-1.5 - 6.0)
    assert end.polygon_xy_m[:, 0].max() == pytest.approx(7 * 3.0 + 1.5 + 6.0)


def test_obstacle_stands_in_its_alley() -> None:
    from orchard_sim.config import ObstacleConfig
    from orchard_sim.world.obstacles import place_obstacles

    layout = generate_layout(small_orchard(), np.random.default_rng(0))
    spec = ObstacleConfig(alley=1, along_m=6.0, size_m=(0.4, 0.4, 1.2))
    layout, course = place_obstacles(layout, (spec,))
    (obstacle,) = layout.obstacles
    np.testing.assert_allclose(obstacle.centre_xyz_m, [6.0, 9.0, 0.6], atol=1e-9)
    assert len(course) == 0  # it stands still: static geometry, not a mover


@pytest.mark.parametrize(("n", "window"), [(6, 5), (50, 5), (100, 7), (201, 31), (31, 31)])
def test_lane_smoothing_is_scipys_savitzky_golay(n: int, window: int) -> None:
    from scipy.signal import savgol_filter

    from orchard_sim.world.layout import quadratic_smooth

    values = np.cumsum(np.random.default_rng(n).normal(size=n))
    for deriv, delta in ((0, 1.0), (1, 0.25)):
        expected = savgol_filter(values, window, 2, deriv=deriv, delta=delta, mode="interp")
        got = quadratic_smooth(values, window, deriv, delta)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-11 * np.abs(expected).max())
