"""Navigation metrics on hand-made trajectories with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from nav_stack.geometry import quat_from_euler
from nav_stack.planning.path import PlannedPath
from orchard_sim.scoring.navigation import (
    EstimateTrack,
    accuracy_metrics,
    completion,
    localization_metrics,
    mode_fractions,
    timing_metrics,
    tracking_metrics,
)
from orchard_sim.sim.truth import GroundTruth


def straight_path(length_m: float = 30.0) -> PlannedPath:
    xy = np.column_stack([np.linspace(0, length_m, 61), np.zeros(61)])
    return PlannedPath.from_polyline(xy, np.zeros(61, dtype=bool), 1.0, 0.5, 0.5)


def truth_along_x(
    speed_mps: float = 1.0, seconds: float = 25.0, y_m: float = 0.0, yaw_rad: float = 0.0
) -> GroundTruth:
    t = np.arange(0.0, seconds, 0.02)
    n = len(t)
    position = np.column_stack([speed_mps * t, np.full(n, y_m), np.zeros(n)])
    quat = np.tile(quat_from_euler(0.0, 0.0, yaw_rad), (n, 1))
    velocity = np.tile([speed_mps, 0.0, 0.0], (n, 1))
    zeros = np.zeros((n, 3))
    return GroundTruth(t, position, quat, velocity, zeros, zeros, np.zeros((n, 4)))


def estimate_of(
    truth: GroundTruth, offset_xyz: np.ndarray, yaw_bias_rad: float = 0.0, dt: float = 0.0
):
    """Estimates at shifted stamps (between the truth samples), off by a fixed offset."""
    stamps = truth.time_s[:-1] + dt
    position = (
        np.column_stack([np.interp(stamps, truth.time_s, truth.position_m[:, k]) for k in range(3)])
        + offset_xyz
    )
    quat = np.tile(quat_from_euler(0.0, 0.0, yaw_bias_rad), (len(stamps), 1))
    return EstimateTrack(stamps, position, quat, np.array(["rtk"] * len(stamps), dtype=object))


def test_constant_lateral_offset_of_the_robot_is_the_tracking_error() -> None:
    m = tracking_metrics(truth_along_x(y_m=0.05), straight_path())
    assert m["tracking_lateral_mean"].value == pytest.approx(0.05, abs=1e-9)
    assert m["tracking_lateral_sd"].value == pytest.approx(0.0, abs=1e-9)
    assert m["tracking_lateral_max"].value == pytest.approx(0.05, abs=1e-9)
    assert np.isnan(m["tracking_lateral_turn_mean"].value)  # no turns on this path


def test_estimate_offsets_split_into_lateral_and_longitudinal() -> None:
    truth = truth_along_x()
    m = localization_metrics(truth, estimate_of(truth, np.array([0.0, 0.05, 0.0])), straight_path())
    assert m["loc_lateral_mean"].value == pytest.approx(0.05, abs=1e-9)
    assert m["loc_longitudinal_mean"].value == pytest.approx(0.0, abs=1e-9)
    assert m["loc_ate_rmse"].value == pytest.approx(0.05, abs=1e-9)
    m = localization_metrics(
        truth, estimate_of(truth, np.array([0.03, -0.04, 0.0])), straight_path()
    )
    assert m["loc_lateral_mean"].value == pytest.approx(0.04, abs=1e-9)
    assert m["loc_longitudinal_mean"].value == pytest.approx(0.03, abs=1e-9)
    assert m["loc_ate_rmse"].value == pytest.approx(0.05, abs=1e-9)
    # The tag study's X / Y split: the map frame's axes.
    assert m["loc_x_rmse"].value == pytest.approx(0.03, abs=1e-9)
    assert m["loc_y_mean"].value == pytest.approx(0.04, abs=1e-9)
    assert m["loc_y_max"].value == pytest.approx(0.04, abs=1e-9)
    # A constant offset moves with the robot: no relative error over 10 m.
    assert m["loc_rpe_10m"].value == pytest.approx(0.0, abs=1e-9)


def test_a_one_degree_heading_bias_is_one_degree() -> None:
    truth = truth_along_x()
    m = localization_metrics(truth, estimate_of(truth, np.zeros(3), np.radians(1.0)), None)
    assert m["loc_heading_mean"].value == pytest.approx(1.0, abs=1e-9)
    assert m["loc_heading_sd"].value == pytest.approx(0.0, abs=1e-9)
    # The heading bias rotates the estimated motion over 10 m by 1 degree: 10 * 2 sin(0.5 deg).
    assert m["loc_rpe_10m"].value == pytest.approx(20.0 * np.sin(np.radians(0.5)), rel=1e-3)


def test_roll_and_pitch_errors_and_the_error_at_the_end() -> None:
    # A robot heading 120 deg, its estimate rolled 2 deg and pitched -0.5 deg off and 4 cm
    # to the side: the Euler errors are those angles whatever the heading.
    truth = truth_along_x(yaw_rad=np.radians(120.0))
    estimate = estimate_of(truth, np.array([0.0, 0.04, 0.0]))
    tilted = quat_from_euler(np.radians(2.0), np.radians(-0.5), np.radians(120.0))
    estimate = EstimateTrack(
        estimate.time_s, estimate.position_m, np.tile(tilted, (len(estimate), 1)), estimate.mode
    )
    m = localization_metrics(truth, estimate, None)
    assert m["loc_roll_mean"].value == pytest.approx(2.0, abs=1e-6)
    assert m["loc_pitch_mean"].value == pytest.approx(0.5, abs=1e-6)
    assert m["loc_pitch_sd"].value == pytest.approx(0.0, abs=1e-6)
    assert m["loc_heading_mean"].value == pytest.approx(0.0, abs=1e-6)
    assert m["loc_horizontal_final"].value == pytest.approx(0.04, abs=1e-9)
    # A drift that grows linearly to 0.5 m at the end: final and max are the last error.
    drifting = estimate_of(truth, np.zeros(3))
    drift = np.linspace(0.0, 0.5, len(drifting))
    moved = drifting.position_m + np.column_stack([drift, np.zeros((len(drift), 2))])
    m = localization_metrics(
        truth, EstimateTrack(drifting.time_s, moved, drifting.quat_wxyz, drifting.mode), None
    )
    assert m["loc_horizontal_final"].value == pytest.approx(0.5, abs=1e-9)
    assert m["loc_horizontal_max"].value == pytest.approx(0.5, abs=1e-9)


def test_shifted_time_base_is_scored_at_the_estimate_stamps() -> None:
    truth = truth_along_x()
    # Stamps 7 ms after the truth samples; the estimate is exact at its own stamps.
    m = localization_metrics(truth, estimate_of(truth, np.zeros(3), dt=0.007), straight_path())
    assert m["loc_ate_horizontal_rmse"].value == pytest.approx(0.0, abs=1e-9)
    # evo's APE associates each estimate with the nearest truth pose instead (within 10 ms).
    step = float(np.median(np.diff(truth.time_s)))
    nearest_lag = min(0.007 % step, step - 0.007 % step)
    assert m["loc_ate_rmse"].value == pytest.approx(nearest_lag * 1.0, rel=0.05)
    # An estimate that is really the pose 0.1 s earlier lags 10 cm at 1 m/s.
    late = estimate_of(truth, np.zeros(3))
    lagging = EstimateTrack(late.time_s + 0.1, late.position_m, late.quat_wxyz, late.mode)
    m = localization_metrics(truth, lagging, straight_path())
    assert m["loc_longitudinal_mean"].value == pytest.approx(0.1, abs=2e-3)


def test_distance_duration_completion_modes_and_timing() -> None:
    truth = truth_along_x(seconds=20.0)
    path = straight_path(30.0)
    scaled = estimate_of(truth, np.zeros(3))
    scaled = EstimateTrack(scaled.time_s, scaled.position_m * 1.02, scaled.quat_wxyz, scaled.mode)
    m = accuracy_metrics(truth, scaled, path)
    true_m = truth.distance_m()
    estimated_m = 1.02 * (truth.time_s[-2] - truth.time_s[0])  # estimates end a sample early
    assert m["distance_accuracy"].value == pytest.approx(
        100 * (1 - abs(estimated_m - true_m) / true_m), abs=1e-6
    )
    assert 97.9 < m["distance_accuracy"].value < 98.2
    planned = path.planned_duration_s()
    actual = truth.time_s[-1] - truth.time_s[0]
    assert m["duration_accuracy"].value == pytest.approx(
        100 * (1 - abs(actual - planned) / planned), abs=1e-9
    )
    assert completion(truth, path) == pytest.approx(20.0 / 30.0, abs=0.01)
    fractions = mode_fractions(np.array(["lost", "rtk", "rtk", "dead_reckoning"]))
    assert fractions["loc_mode_rtk_fraction"].value == 0.5
    timing = timing_metrics(np.array([0.001, 0.002, 0.003]))
    assert timing["localizer_update_p50"].value == pytest.approx(2.0)
    assert timing["localizer_update_p50"].unit == "ms"


def test_fixed_points_read_the_error_at_14_stations() -> None:
    from orchard_sim.scoring.navigation import fixed_point_metrics

    truth = truth_along_x(seconds=30.0)
    est = estimate_of(truth, np.array([0.0, 0.04, 0.0]), np.radians(0.5))
    m = fixed_point_metrics(truth, est, straight_path(28.0))
    assert m["loc_fixed_points_lateral_mean"].value == pytest.approx(0.04, abs=1e-6)
    assert m["loc_fixed_points_lateral_sd"].value == pytest.approx(0.0, abs=1e-6)
    assert m["loc_fixed_points_heading_mean"].value == pytest.approx(0.5, abs=1e-6)
    assert "14 fixed points" in m["loc_fixed_points_lateral_mean"].description
