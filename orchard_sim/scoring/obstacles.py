"""How a run dealt with obstacles: collisions by kind, clearance, stops, time lost.

All from ground truth: the robot's true footprint (the Scout's chassis rectangle) against each
obstacle's true outline (a box's rectangle, a person's circle) where it was at each sample.
"""

from __future__ import annotations

import numpy as np

from orchard_sim.robot.scout import SCOUT, chassis_gaps_m
from orchard_sim.scoring.metrics import Metric
from orchard_sim.sim.truth import GroundTruth
from orchard_sim.world.layout import OrchardLayout
from orchard_sim.world.obstacles import ObstacleCourse

OUTLINE_STEP_M = 0.05
"""Obstacle outlines are sampled this densely for the clearance."""

STOPPED_MPS = 0.05
"""Slower than this the robot stands."""

MOVING_MPS = 0.2
"""Faster than this it drives (between the two, a stop has not begun or ended)."""

MIN_STOP_S = 0.5
"""A stop lasts at least this long."""


def _outline(shape: str, size_m: np.ndarray) -> np.ndarray:
    """(M, 2) points on a shape's horizontal outline, in its own frame (length along x)."""
    if shape in ("capsule", "cylinder"):
        radius = 0.5 * float(size_m[0])
        n = max(12, int(np.ceil(2.0 * np.pi * radius / OUTLINE_STEP_M)))
        angle = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        return radius * np.column_stack([np.cos(angle), np.sin(angle)])
    half_x, half_y = 0.5 * float(size_m[0]), 0.5 * float(size_m[1])
    corners = np.array([[half_x, half_y], [-half_x, half_y], [-half_x, -half_y], [half_x, -half_y]])
    points = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / OUTLINE_STEP_M)))
        points.append(a + np.linspace(0.0, 1.0, n, endpoint=False)[:, None] * (b - a))
    return np.concatenate(points)


def _gap_to_chassis(points_xy: np.ndarray, centre_xy: np.ndarray, yaw_rad: float) -> float:
    """Smallest distance from points to the chassis rectangle (0 where one is inside)."""
    return float(
        np.min(chassis_gaps_m(points_xy - centre_xy, yaw_rad, SCOUT.length_m, SCOUT.width_m))
    )


def obstacle_clearance_m(
    truth: GroundTruth, layout: OrchardLayout, course: ObstacleCourse | None
) -> float:
    """Smallest gap between the chassis and any obstacle (standing or moving) over the run."""
    if len(truth) == 0:
        return float("inf")
    yaw = truth.yaw_rad()
    best = np.inf
    for obstacle in layout.obstacles:
        outline = _outline(obstacle.shape, obstacle.size_m)
        c, s = np.cos(obstacle.yaw_rad), np.sin(obstacle.yaw_rad)
        world = outline @ np.array([[c, s], [-s, c]]) + obstacle.centre_xyz_m[:2]
        reach = float(np.max(np.linalg.norm(outline, axis=1))) + SCOUT.length_m + 2.0
        near = np.flatnonzero(
            np.linalg.norm(truth.position_m[:, :2] - obstacle.centre_xyz_m[:2], axis=1) < reach
        )
        for k in near:
            best = min(best, _gap_to_chassis(world, truth.position_m[k, :2], float(yaw[k])))
    for mover in course.movers if course is not None else ():
        outline = _outline(mover.shape, mover.size_m)
        xy, heading = mover.xy_yaw_at(truth.time_s)
        present = mover.present_at(truth.time_s)
        reach = float(np.max(np.linalg.norm(outline, axis=1))) + SCOUT.length_m + 2.0
        near = np.flatnonzero(
            present & (np.linalg.norm(truth.position_m[:, :2] - xy, axis=1) < reach)
        )
        for k in near:
            c, s = np.cos(heading[k]), np.sin(heading[k])
            world = outline @ np.array([[c, s], [-s, c]]) + xy[k]
            best = min(best, _gap_to_chassis(world, truth.position_m[k, :2], float(yaw[k])))
    return float(best)


def count_stops(truth: GroundTruth) -> int:
    """Times the robot stood for at least :data:`MIN_STOP_S` between driving and driving."""
    if len(truth) < 2:
        return 0
    speed = np.linalg.norm(truth.linear_velocity_mps[:, :2], axis=1)
    stops, driving, stopped_since = 0, False, None
    for t, v in zip(truth.time_s, speed, strict=True):
        if v > MOVING_MPS:
            if stopped_since is not None and driving and t - stopped_since >= MIN_STOP_S:
                stops += 1
            driving, stopped_since = True, None
        elif v < STOPPED_MPS and driving and stopped_since is None:
            stopped_since = t
    return stops


def obstacle_metrics(
    truth: GroundTruth,
    collisions_by_kind: dict[str, int],
    layout: OrchardLayout,
    course: ObstacleCourse | None,
    local_planner_s: np.ndarray,
    plan_states: list[str],
) -> dict[str, Metric]:
    """Collisions by kind, clearance to obstacles, stops, local planner time and states."""
    kinds = {o.kind for o in layout.obstacles} | {
        m.kind for m in (course.movers if course is not None else ())
    }
    out: dict[str, Metric] = {
        "collisions_trees": Metric(
            float(collisions_by_kind.get("tree", 0)), "count", "contacts begun with trunks"
        ),
        "collisions_posts": Metric(
            float(collisions_by_kind.get("post", 0)), "count", "contacts begun with posts, brackets"
        ),
        "collisions_obstacles": Metric(
            float(sum(n for k, n in collisions_by_kind.items() if k not in ("tree", "post"))),
            "count",
            "contacts begun with obstacles (static and moving)",
        ),
        "stops": Metric(
            float(count_stops(truth)), "count", f"stands of {MIN_STOP_S} s or more between drives"
        ),
    }
    for kind in sorted(kinds):
        out[f"collisions_{kind}"] = Metric(
            float(collisions_by_kind.get(kind, 0)), "count", f"contacts begun with a {kind}"
        )
    if kinds:
        out["min_clearance_obstacles"] = Metric(
            obstacle_clearance_m(truth, layout, course),
            "m",
            "smallest gap between the chassis and an obstacle's outline (truth)",
        )
    if len(local_planner_s):
        p50, p95 = np.percentile(local_planner_s * 1e3, [50, 95])
        out["local_planner_p50"] = Metric(
            float(p50), "ms", "median wall time of a local planning step"
        )
        out["local_planner_p95"] = Metric(float(p95), "ms", "95th percentile of the same")
        states = np.array(plan_states)
        for state in ("detour", "wait"):
            out[f"local_{state}_fraction"] = Metric(
                float(np.mean(states == state)), "fraction", f"control periods in state {state}"
            )
    return out
