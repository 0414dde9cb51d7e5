"""The map's accuracy against the truth: a map with a known rigid error is scored as having it."""

from __future__ import annotations

import numpy as np
import pytest

from orchard_sim.config import OrchardConfig
from orchard_sim.scoring.map_accuracy import map_metrics
from orchard_sim.world.layout import generate_layout


def trunk_map(layout, yaw_deg: float, shift_xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A trellis map of ring points around every trunk (0.3-0.55 m up) and a flat ground
    cloud, turned by ``yaw_deg`` about the trunks' centre and shifted by ``shift_xy_m``."""
    rng = np.random.default_rng(3)
    base = layout.tree_base_xyz_m
    angle = rng.uniform(0, 2 * np.pi, (len(base), 60))
    height = rng.uniform(0.3, 0.55, (len(base), 60))
    ring = np.stack(
        [
            base[:, :1] + 0.05 * np.cos(angle),
            base[:, 1:2] + 0.05 * np.sin(angle),
            base[:, 2:3] + height,
        ],
        -1,
    ).reshape(-1, 3)
    low, high = base[:, :2].min(0) - 3, base[:, :2].max(0) + 3
    ground_xy = rng.uniform(low, high, (4000, 2))
    ground = np.column_stack([ground_xy, np.full(len(ground_xy), base[:, 2].mean())])
    centre = base[:, :2].mean(0)
    yaw = np.radians(yaw_deg)
    turn = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])

    def move(points: np.ndarray) -> np.ndarray:
        out = points.copy()
        out[:, :2] = (points[:, :2] - centre) @ turn.T + centre + shift_xy_m
        return out

    return move(ring), move(np.vstack([ring, ground]))


@pytest.mark.parametrize(("yaw_deg", "shift"), [(0.0, (0.0, 0.0)), (0.2, (0.05, -0.03))])
def test_a_turned_and_shifted_map_is_scored_with_its_turn_and_shift(
    yaw_deg: float, shift: tuple[float, float]
) -> None:
    layout = generate_layout(OrchardConfig(n_rows=3, trees_per_row=8), np.random.default_rng(0))
    trellis, raw = trunk_map(layout, yaw_deg, np.array(shift))
    m = map_metrics(trellis, raw, layout)
    assert m["map_trunks_matched_fraction"].value == pytest.approx(1.0)
    # Ring centroids of 60 random points: ~5 mm each; the fit over 24 trunks is finer.
    assert m["map_georef_yaw_deg"].value == pytest.approx(yaw_deg, abs=0.02)
    assert m["map_georef_offset_m"].value == pytest.approx(np.hypot(*shift), abs=0.003)
    # A rigid motion leaves the distances between trunks as they were.
    assert m["map_along_error_mean"].value < 0.01
