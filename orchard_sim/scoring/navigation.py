"""How well the navigation stack did: pure functions of truth, estimate, path and layout.

Conventions: the frame is the survey frame, so no trajectory alignment is done (an offset of
the map is an error the robot really has). Errors in the *path frame* are split along the
planned path's tangent (longitudinal) and normal (lateral, left positive) at the true
position's closest path point. Means and SDs of lateral and heading errors are of absolute
values, as the reference studies report them. Estimates are compared with the truth
interpolated at the estimate's own stamp, so a localizer whose estimate lags is scored on
where the robot was at the time it claims.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation, Slerp

from nav_stack.geometry import polyline_arc_length, project_on_polyline, quat_yaw_rad, wrap_angle
from nav_stack.planning.path import PlannedPath
from orchard_sim.robot.scout import SCOUT, chassis_gaps_m
from orchard_sim.scoring.metrics import Metric
from orchard_sim.sim.truth import GroundTruth
from orchard_sim.world.layout import OrchardLayout

MOVING_SPEED_MPS = 0.05
"""Tracking error is scored while the robot moves faster than this."""

RPE_DISTANCE_M = 10.0
"""Relative pose error is taken over this distance travelled."""


@dataclass(frozen=True, eq=False)
class EstimateTrack:
    """A localizer's estimates, one per control period once it had one.

    Attributes:
        time_s: (N,) the estimates' stamps.
        position_m: (N, 3) estimated base_link positions.
        quat_wxyz: (N, 4) estimated orientations.
        mode: (N,) the localizer's mode at each.
        covariance: (N, 6, 6) the covariance each stated (x, y, z, roll, pitch, yaw), or None.
    """

    time_s: np.ndarray
    position_m: np.ndarray
    quat_wxyz: np.ndarray
    mode: np.ndarray
    covariance: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.time_s)

    def yaw_rad(self) -> np.ndarray:
        """Estimated heading (unwrapped)."""
        return np.unwrap(quat_yaw_rad(self.quat_wxyz))


def project_on_path(
    path: PlannedPath, xy_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest point of the path polyline to each query point.

    Returns:
        Arc length of the closest point (N,), signed lateral offset of the query to the left
        of the path (N,), and the path's unit tangent there (N, 2).
    """
    projection = project_on_polyline(xy_m, path.points_xy_m, path.arc_length_m)
    return projection.arc_length_m, projection.lateral_m, projection.tangent


def _stats(prefix: str, values: np.ndarray, unit: str, what: str) -> dict[str, Metric]:
    if len(values) == 0:
        nan = float("nan")
        return {
            f"{prefix}_mean": Metric(nan, unit, f"mean of {what} (no samples)"),
            f"{prefix}_sd": Metric(nan, unit, f"SD of {what} (no samples)"),
            f"{prefix}_max": Metric(nan, unit, f"max of {what} (no samples)"),
        }
    return {
        f"{prefix}_mean": Metric(float(np.mean(values)), unit, f"mean of {what}"),
        f"{prefix}_sd": Metric(float(np.std(values)), unit, f"SD of {what}"),
        f"{prefix}_max": Metric(float(np.max(values)), unit, f"max of {what}"),
    }


def tracking_metrics(truth: GroundTruth, path: PlannedPath) -> dict[str, Metric]:
    """The true position's lateral deviation from the planned path, while moving.

    Reported over the whole path, over straight alleys and over headland turns.
    """
    speed = np.linalg.norm(truth.linear_velocity_mps[:, :2], axis=1)
    moving = speed > MOVING_SPEED_MPS
    xy = truth.position_m[moving, :2]
    if len(xy):
        s, lateral, _ = project_on_path(path, xy)
        turn = np.interp(s, path.arc_length_m, path.in_turn.astype(float)) > 0.5
    else:
        lateral, turn = np.zeros(0), np.zeros(0, dtype=bool)
    error = np.abs(lateral)
    out = _stats("tracking_lateral", error, "m", "|lateral deviation| of the truth from the path")
    out.update(_stats("tracking_lateral_straight", error[~turn], "m", "tracking error on alleys"))
    out.update(_stats("tracking_lateral_turn", error[turn], "m", "tracking error on U-turns"))
    heading = path_heading_error_deg(truth, path, moving)
    out.update(
        _stats(
            "tracking_heading",
            heading[~turn] if len(heading) else heading,
            "deg",
            "|true heading - the path's direction| on the alleys (the NDT study's heading "
            "measure: the robot's heading against the planned path)",
        )
    )
    return out


def path_heading_error_deg(
    truth: GroundTruth, path: PlannedPath, rows: np.ndarray | slice = slice(None)
) -> np.ndarray:
    """|True heading - the planned path's direction at the closest path point|, degrees.

    What the NDT study calls the heading deviation: the robot's (IMU) heading against the
    path it should follow, which includes how the controller steers, not only what the
    localizer believes. Taken at the truth rows ``rows``.
    """
    xy = truth.position_m[rows, :2]
    if not len(xy):
        return np.zeros(0)
    _, _, tangent = project_on_path(path, xy)
    direction = np.arctan2(tangent[:, 1], tangent[:, 0])
    return np.degrees(np.abs(wrap_angle(truth.yaw_rad()[rows] - direction)))


def _truth_at(truth: GroundTruth, time_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Truth position and (unwrapped) yaw interpolated at the given times."""
    position = np.column_stack(
        [np.interp(time_s, truth.time_s, truth.position_m[:, k]) for k in range(3)]
    )
    return position, np.interp(time_s, truth.time_s, truth.yaw_rad())


EVO_MAX_DIFF_S = 0.01
"""evo's default ``--t_max_diff`` for associating poses by stamp."""


def matching_indices(
    stamps_short: np.ndarray, stamps_long: np.ndarray, max_diff_s: float = EVO_MAX_DIFF_S
) -> tuple[np.ndarray, np.ndarray]:
    """Pose association as evo's ``sync.matching_time_indices`` does it (sorted stamps).

    For each stamp of ``stamps_short``, the nearest stamp of ``stamps_long`` (the later one
    only if strictly nearer) if it is within ``max_diff_s``; returns both index arrays.
    """
    short = np.asarray(stamps_short, dtype=float)
    long = np.asarray(stamps_long, dtype=float)
    inside = (short >= long[0] - max_diff_s) & (short <= long[-1] + max_diff_s)
    idx_short = np.flatnonzero(inside)
    s = short[idx_short]
    upper = np.minimum(np.searchsorted(long, s, side="right"), len(long) - 1)
    diff_ub = long[upper] - s
    diff_lb = np.where(upper > 0, s - long[np.maximum(upper - 1, 0)], np.inf)
    take_ub = (diff_ub <= max_diff_s) & (diff_ub < diff_lb)
    take_lb = ~take_ub & (diff_lb <= max_diff_s)
    chosen = np.where(take_ub, upper, upper - 1)
    keep = take_ub | take_lb
    return idx_short[keep], chosen[keep]


def ape_translation_rmse(
    reference_time_s: np.ndarray,
    reference_xyz_m: np.ndarray,
    estimate_time_s: np.ndarray,
    estimate_xyz_m: np.ndarray,
    max_diff_s: float = EVO_MAX_DIFF_S,
) -> float:
    """RMS of the 3D translation error as ``evo_ape tum REF EST`` gives it (no alignment).

    evo associates the trajectory with fewer poses to the other by nearest stamp
    (:func:`matching_indices`); NaN when no pose matches.
    """
    if len(reference_time_s) == 0 or len(estimate_time_s) == 0:
        return float("nan")
    if len(reference_time_s) > len(estimate_time_s):
        i_est, i_ref = matching_indices(estimate_time_s, reference_time_s, max_diff_s)
    else:
        i_ref, i_est = matching_indices(reference_time_s, estimate_time_s, max_diff_s)
    if not len(i_ref):
        return float("nan")
    error = np.asarray(estimate_xyz_m)[i_est] - np.asarray(reference_xyz_m)[i_ref]
    return float(np.sqrt(np.mean(np.sum(error**2, axis=1))))


def localization_metrics(
    truth: GroundTruth, estimate: EstimateTrack, path: PlannedPath | None
) -> dict[str, Metric]:
    """Estimate against truth: ATE, path-frame errors, heading error, RPE per 10 m.

    Without a path the lateral / longitudinal split is taken along the true direction of
    travel.
    """
    if len(estimate) == 0:
        nan = float("nan")
        return {
            name: Metric(nan, unit, "no estimate")
            for name, unit in (
                ("loc_ate_rmse", "m"),
                ("loc_ate_horizontal_rmse", "m"),
                ("loc_lateral_mean", "m"),
                ("loc_lateral_sd", "m"),
                ("loc_heading_mean", "deg"),
                ("loc_heading_sd", "deg"),
                ("loc_roll_mean", "deg"),
                ("loc_pitch_mean", "deg"),
                ("loc_horizontal_final", "m"),
                ("loc_horizontal_max", "m"),
            )
        }
    position, yaw = _truth_at(truth, estimate.time_s)
    error = estimate.position_m - position
    horizontal = error[:, :2]
    if path is not None:
        _, _, tangent = project_on_path(path, position[:, :2])
    else:
        tangent = np.column_stack([np.cos(yaw), np.sin(yaw)])
    longitudinal = np.einsum("nk,nk->n", horizontal, tangent)
    lateral = tangent[:, 0] * horizontal[:, 1] - tangent[:, 1] * horizontal[:, 0]
    heading = np.degrees(np.abs(wrap_angle(estimate.yaw_rad() - yaw)))
    out = {
        "loc_ate_rmse": Metric(
            ape_translation_rmse(
                truth.time_s, truth.position_m, estimate.time_s, estimate.position_m
            ),
            "m",
            "3D position error, RMS, without alignment: evo's APE (translation part) of "
            "estimate.tum against truth.tum, poses associated by nearest stamp within 10 ms",
        ),
        "loc_ate_horizontal_rmse": Metric(
            float(np.sqrt(np.mean(np.sum(horizontal**2, axis=1)))),
            "m",
            "horizontal position error, RMS (no alignment: the survey frame), truth "
            "interpolated at the estimates' stamps",
        ),
        "loc_vertical_rmse": Metric(
            float(np.sqrt(np.mean(error[:, 2] ** 2))), "m", "vertical position error, RMS"
        ),
    }
    out.update(_stats("loc_lateral", np.abs(lateral), "m", "|lateral error| in the path frame"))
    out.update(
        _stats(
            "loc_longitudinal", np.abs(longitudinal), "m", "|longitudinal error| in the path frame"
        )
    )
    out.update(_stats("loc_heading", heading, "deg", "|heading error|"))
    roll, pitch = attitude_errors_deg(truth, estimate)
    out.update(_stats("loc_roll", np.abs(roll), "deg", "|roll error|"))
    out.update(_stats("loc_pitch", np.abs(pitch), "deg", "|pitch error|"))
    horizontal_norm = np.linalg.norm(horizontal, axis=1)
    out["loc_horizontal_final"] = Metric(
        float(horizontal_norm[-1]), "m", "horizontal position error of the last estimate"
    )
    out["loc_horizontal_max"] = Metric(
        float(horizontal_norm.max()), "m", "largest horizontal position error"
    )
    for k, axis in enumerate(("x", "y")):
        # The tag study's X / Y deviations: along the map frame's east and north axes.
        what = f"|{axis} error| (map frame: {'east' if k == 0 else 'north'})"
        out.update(_stats(f"loc_{axis}", np.abs(horizontal[:, k]), "m", what))
        out[f"loc_{axis}_rmse"] = Metric(
            float(np.sqrt(np.mean(horizontal[:, k] ** 2))), "m", f"RMS of the {axis} error"
        )
    out["loc_rpe_10m"] = Metric(
        _rpe(position[:, :2], yaw, estimate.position_m[:, :2], estimate.yaw_rad()),
        "m",
        f"mean translation error of the motion over each {RPE_DISTANCE_M:.0f} m travelled",
    )
    return out


def attitude_errors_deg(
    truth: GroundTruth, estimate: EstimateTrack
) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch errors (deg) of each estimate against the truth at its stamp.

    The error is the Z-Y-X Euler angles of the estimated orientation minus the truth's
    (slerped at the estimate's stamp), wrapped to +-180 deg. Estimates outside the truth's
    time span are scored against its first or last pose.
    """
    true_rotation = Rotation.from_quat(truth.quat_wxyz[:, [1, 2, 3, 0]])
    if len(truth) > 1:
        stamps = np.clip(estimate.time_s, truth.time_s[0], truth.time_s[-1])
        true_rotation = Slerp(truth.time_s, true_rotation)(stamps)
    else:
        true_rotation = Rotation.concatenate([true_rotation] * len(estimate))
    estimated = Rotation.from_quat(estimate.quat_wxyz[:, [1, 2, 3, 0]])
    true_euler = true_rotation.as_euler("ZYX")
    est_euler = estimated.as_euler("ZYX")
    error = np.degrees(wrap_angle(est_euler - true_euler))
    return error[:, 2], error[:, 1]


def _rpe(
    true_xy: np.ndarray, true_yaw: np.ndarray, est_xy: np.ndarray, est_yaw: np.ndarray
) -> float:
    travelled = polyline_arc_length(true_xy)
    if travelled[-1] < RPE_DISTANCE_M:
        return float("nan")
    starts = np.flatnonzero(travelled <= travelled[-1] - RPE_DISTANCE_M)
    ends = np.searchsorted(travelled, travelled[starts] + RPE_DISTANCE_M)

    def local(xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        d = xy[ends] - xy[starts]
        c, s = np.cos(yaw[starts]), np.sin(yaw[starts])
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])

    return float(np.mean(np.linalg.norm(local(est_xy, est_yaw) - local(true_xy, true_yaw), axis=1)))


def accuracy_metrics(
    truth: GroundTruth, estimate: EstimateTrack, path: PlannedPath | None
) -> dict[str, Metric]:
    """The INS study's distance and duration accuracy, in percent (100 = exact).

    Distance accuracy compares the distance the estimate says was travelled with the true
    distance; duration accuracy compares the time the path's speed profile plans for the
    route with the time the robot actually took (from starting to move until it stopped).
    """
    true_distance = truth.distance_m()
    out = {}
    if len(estimate) > 1 and true_distance > 0:
        est_distance = float(
            np.linalg.norm(np.diff(estimate.position_m[:, :2], axis=0), axis=1).sum()
        )
        out["distance_accuracy"] = Metric(
            100.0 * (1.0 - abs(est_distance - true_distance) / true_distance),
            "%",
            "100 * (1 - |estimated - true distance| / true distance)",
        )
    else:
        out["distance_accuracy"] = Metric(float("nan"), "%", "no estimate or no motion")
    speed = np.linalg.norm(truth.linear_velocity_mps[:, :2], axis=1)
    moving = np.flatnonzero(speed > MOVING_SPEED_MPS)
    if path is not None and len(moving) > 1:
        actual = float(truth.time_s[moving[-1]] - truth.time_s[moving[0]])
        planned = path.planned_duration_s()
        out["duration_accuracy"] = Metric(
            100.0 * (1.0 - abs(actual - planned) / planned),
            "%",
            "100 * (1 - |actual - planned time to traverse| / planned)",
        )
    else:
        out["duration_accuracy"] = Metric(float("nan"), "%", "no path or no motion")
    return out


def completion(truth: GroundTruth, path: PlannedPath | None, tolerance_m: float = 1.0) -> float:
    """Fraction of the path's length the robot reached (within ``tolerance_m`` of it)."""
    if path is None or len(truth) == 0:
        return 0.0
    s, lateral, _ = project_on_path(path, truth.position_m[:, :2])
    near = np.abs(lateral) < tolerance_m
    end_gap = np.linalg.norm(truth.position_m[:, :2] - path.points_xy_m[-1], axis=1)
    reached = float(np.max(s[near])) if near.any() else 0.0
    if end_gap.min() < 0.3:
        reached = path.length_m
    return reached / path.length_m if path.length_m > 0 else 0.0


def min_clearance_m(
    truth: GroundTruth, layout: OrchardLayout, length_m: float, width_m: float
) -> float:
    """Smallest gap between the robot's footprint and a trunk, post, bracket or obstacle.

    The footprint is the chassis rectangle at each truth sample; trunks and posts are circles
    of their radius; obstacles count by their centre less half their smallest extent.
    """
    cfg = layout.config
    centres = [layout.tree_base_xyz_m[:, :2], layout.post_base_xyz_m[:, :2]]
    radii = [
        np.full(len(layout.tree_base_xyz_m), cfg.tree.trunk_radius_m),
        np.full(len(layout.post_base_xyz_m), cfg.trellis.post_radius_m),
    ]
    if len(layout.bracket_base_xyz_m):
        centres.append(layout.bracket_base_xyz_m[:, :2])
        radii.append(np.full(len(layout.bracket_base_xyz_m), 0.03))
    for obstacle in layout.obstacles:
        centres.append(obstacle.centre_xyz_m[None, :2])
        radii.append(np.array([0.5 * float(np.min(obstacle.size_m[:2]))]))
    xy, radius = np.concatenate(centres), np.concatenate(radii)
    if len(xy) == 0 or len(truth) == 0:
        return float("inf")
    tree = cKDTree(xy)
    yaw = truth.yaw_rad()
    best = np.inf
    reach = 0.5 * np.hypot(length_m, width_m) + 3.0
    for k in range(0, len(truth), 5):
        p = truth.position_m[k, :2]
        idx = tree.query_ball_point(p, reach)
        if not idx:
            continue
        gap = chassis_gaps_m(xy[idx] - p, float(yaw[k]), length_m, width_m) - radius[idx]
        best = min(best, float(gap.min()))
    return best


def mode_fractions(estimate_modes: np.ndarray) -> dict[str, Metric]:
    """Fraction of control periods the localizer spent in each mode."""
    out: dict[str, Metric] = {}
    if len(estimate_modes) == 0:
        return out
    for mode in sorted(set(estimate_modes.tolist())):
        out[f"loc_mode_{mode}_fraction"] = Metric(
            float(np.mean(estimate_modes == mode)), "fraction", f"time in localizer mode {mode}"
        )
    return out


def timing_metrics(update_durations_s: np.ndarray) -> dict[str, Metric]:
    """Median and 95th percentile of the wall-clock time of a localizer update."""
    values = [float("nan"), float("nan")]
    if len(update_durations_s):
        values = [float(v) * 1e3 for v in np.percentile(update_durations_s, [50, 95])]
    return {
        "localizer_update_p50": Metric(values[0], "ms", "median wall time of a localizer update"),
        "localizer_update_p95": Metric(values[1], "ms", "95th percentile of the same"),
    }


def navigation_metrics(
    truth: GroundTruth,
    estimate: EstimateTrack,
    path: PlannedPath | None,
    layout: OrchardLayout,
    modes: np.ndarray,
    update_durations_s: np.ndarray,
) -> dict[str, Metric]:
    """Every navigation metric of a run (tracking, localization, accuracy, safety, compute).

    Args:
        truth: Ground truth of the run.
        estimate: The localizer's estimates.
        path: The planned path (None if the robot never had one).
        layout: The orchard (for the clearance to trunks and posts).
        modes: The localizer's mode at each control period.
        update_durations_s: Wall time of each localizer update.
    """
    out: dict[str, Metric] = {}
    if path is not None:
        out.update(tracking_metrics(truth, path))
    else:
        out.update(_stats("tracking_lateral", np.zeros(0), "m", "tracking error (no path)"))
    out.update(localization_metrics(truth, estimate, path))
    out.update(fixed_point_metrics(truth, estimate, path))
    out.update(accuracy_metrics(truth, estimate, path))
    out["completion"] = Metric(completion(truth, path), "fraction", "fraction of the path driven")
    out["min_clearance"] = Metric(
        min_clearance_m(truth, layout, SCOUT.length_m, SCOUT.width_m),
        "m",
        "smallest gap between the chassis and a trunk, post, bracket or obstacle",
    )
    out.update(mode_fractions(modes))
    out.update(timing_metrics(update_durations_s))
    return out


FIXED_POINTS = 14
"""Stations of the fixed-point test (the NDT study used 14 reference points)."""


def fixed_point_metrics(
    truth: GroundTruth,
    estimate: EstimateTrack,
    path: PlannedPath | None,
    stations: int = FIXED_POINTS,
) -> dict[str, Metric]:
    """The NDT study's fixed-point test, taken on the move.

    ``stations`` points are spread evenly over the alleys of the path (not the U-turns); at
    the moment the true position passes each one, the estimate's lateral error (path frame)
    and heading error are read. The study parked the robot on surveyed points; reading them
    while passing at the run's speed is the simulated equivalent.
    """
    names = ("lateral_mean", "lateral_sd", "lateral_max", "heading_mean", "heading_sd")
    nan = {
        f"loc_fixed_points_{n}": Metric(float("nan"), "m" if "lateral" in n else "deg", "")
        for n in names
    }
    nan.update(
        {
            f"tracking_fixed_points_heading_{n}": Metric(float("nan"), "deg", "")
            for n in ("mean", "sd")
        }
    )
    if path is None or len(estimate) < 2 or len(truth) < 2:
        return nan
    straight = path.arc_length_m[~path.in_turn]
    if len(straight) < stations:
        return nan
    picks = straight[np.linspace(0, len(straight) - 1, stations + 2).astype(int)[1:-1]]
    s_true, lat_true, _ = project_on_path(path, truth.position_m[:, :2])
    progress = np.maximum.accumulate(s_true)
    k = np.searchsorted(progress, picks)
    k = k[k < len(truth)]  # stations the robot reached
    if not len(k):
        return nan
    t = truth.time_s[k]
    j = np.clip(np.searchsorted(estimate.time_s, t), 0, len(estimate) - 1)
    est_xy = np.column_stack(
        [np.interp(t, estimate.time_s, estimate.position_m[:, i]) for i in range(2)]
    )
    _, lat_est, _ = project_on_path(path, est_xy)
    lateral = np.abs(lat_est - lat_true[k])
    heading = np.abs(np.degrees(wrap_angle(estimate.yaw_rad()[j] - truth.yaw_rad()[k])))
    lat, head = np.array(lateral), np.array(heading)
    to_path = path_heading_error_deg(truth, path, k)
    what = f"at {len(lat)} fixed points along the alleys"
    return {
        "tracking_fixed_points_heading_mean": Metric(
            float(to_path.mean()),
            "deg",
            f"|true heading - the path's direction| {what} (the NDT study's heading measure)",
        ),
        "tracking_fixed_points_heading_sd": Metric(float(to_path.std()), "deg", "SD of the same"),
        "loc_fixed_points_lateral_mean": Metric(float(lat.mean()), "m", f"|lateral error| {what}"),
        "loc_fixed_points_lateral_sd": Metric(float(lat.std()), "m", "SD of the same"),
        "loc_fixed_points_lateral_max": Metric(float(lat.max()), "m", "max of the same"),
        "loc_fixed_points_heading_mean": Metric(
            float(head.mean()), "deg", f"|heading error| {what}"
        ),
        "loc_fixed_points_heading_sd": Metric(float(head.std()), "deg", "SD of the same"),
    }
