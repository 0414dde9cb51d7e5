"""Scoring: metrics as pure functions of ground truth, with names and units."""

from __future__ import annotations

import fnmatch

METRIC_PATTERNS = (
    "distance_driven_m",
    "duration_s",
    "mean_speed_mps",
    "route_length_m",
    "route_completed",
    "collisions",
    "rtf",
    "control_hold_fraction",
    "gnss_*_fraction",
    "gnss_fixed_horizontal_rmse_m",
    "lidar_points_per_scan",
    "*_messages",
    "tracking_lateral_mean",
    "tracking_lateral_sd",
    "tracking_lateral_max",
    "tracking_lateral_straight_*",
    "tracking_lateral_turn_*",
    "tracking_heading_mean",
    "tracking_heading_sd",
    "tracking_heading_max",
    "tracking_fixed_points_heading_*",
    "loc_ate_rmse",
    "loc_ate_horizontal_rmse",
    "loc_vertical_rmse",
    "loc_lateral_*",
    "loc_longitudinal_*",
    "loc_heading_*",
    "loc_rpe_10m",
    "loc_fixed_points_*",
    "map_*",
    "mapping_score_mean",
    "distance_accuracy",
    "duration_accuracy",
    "completion",
    "min_clearance",
    "loc_mode_*_fraction",
    "localizer_update_p50",
    "localizer_update_p95",
    "collisions_*",
    "min_clearance_obstacles",
    "stops",
    "local_planner_p50",
    "local_planner_p95",
    "local_*_fraction",
    "time_lost_s",
    "clear_duration_s",
    "loc_nees",
    "loc_misleading_fraction",
    "loc_silent_error",
    "fault*_detect_s",
    "fault*_recover_s",
    "fault*_silent_error",
    "fault*_misleading_s",
)
"""Every metric name a run can report (glob patterns where a family depends on the run)."""


def is_metric_name(name: str) -> bool:
    """Whether ``name`` is a metric a run can report (gates check names before running)."""
    return any(fnmatch.fnmatchcase(name, pattern) for pattern in METRIC_PATTERNS)
