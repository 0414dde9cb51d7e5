"""Planners on the vector map: serpentine coverage of alleys, and point to point."""

from __future__ import annotations

import numpy as np

from nav_stack.messages import Mission, NavContext
from nav_stack.planning import check_turns
from nav_stack.planning.path import PlannedPath
from nav_stack.planning.vector_map import VectorMap

BRAKING_FRACTION = 0.5
"""Speed profiles brake at this fraction of the robot's acceleration limit."""


class _Planner:
    """Base of the planners: keeps the robot's speeds and limits."""

    name = "planner"

    def __init__(self, context: NavContext) -> None:
        self.context = context


class SerpentinePlanner(_Planner):
    """Coverage: down each alley of the mission in turn, a U-turn between consecutive ones.

    The first alley is driven in the direction that starts nearer the robot; each next alley
    is entered from the end where the previous one was left, through the map's U-turn
    connection (the shortest chain of lanes between them).

    Args:
        context: The robot's speeds and limits.
    """

    name = "serpentine"

    def plan(
        self, vector_map: VectorMap, start_xy_yaw: tuple[float, float, float], mission: Mission
    ) -> PlannedPath:
        """The coverage path of ``mission.alleys``.

        Raises:
            ValueError: If the mission names no alleys or an alley the map lacks, or two
                consecutive alleys farther apart than the map's U-turns reach.
        """
        alleys = mission.alleys or tuple(range(vector_map.n_alleys))
        for alley in alleys:
            if not 0 <= alley < vector_map.n_alleys:
                raise ValueError(
                    f"alley {alley} is not in the map (alleys 0..{vector_map.n_alleys - 1})"
                )
        check_turns(alleys)
        start = np.array(start_xy_yaw[:2])
        forward_chain = vector_map.alley_lanes(alleys[0], forward=True)
        first_xy = vector_map.node_xy(vector_map.lane_bnid[forward_chain[0]])
        last_xy = vector_map.node_xy(vector_map.lane_fnid[forward_chain[-1]])
        forward = np.linalg.norm(first_xy - start) <= np.linalg.norm(last_xy - start)
        lanes: list[int] = []
        for alley in alleys:
            chain = vector_map.alley_lanes(alley, forward)
            if lanes:
                lanes += vector_map.shortest_lanes(lanes[-1], chain[0])[1:-1]
            lanes += chain
            forward = not forward
        return _path_of(vector_map, lanes, self.context)


class PointToPointPlanner(_Planner):
    """The shortest drive along the map's lanes from the robot to ``mission.goal_xy_m``.

    The path starts at the lane point nearest the robot whose direction is within 90° of its
    heading, follows the lane graph (alleys and headland U-turns), and ends at the lane point
    nearest the goal.

    Args:
        context: The robot's speeds and limits.
    """

    name = "point_to_point"

    def plan(
        self, vector_map: VectorMap, start_xy_yaw: tuple[float, float, float], mission: Mission
    ) -> PlannedPath:
        """The path to the goal.

        Raises:
            ValueError: If the mission has no goal, or the goal cannot be reached.
        """
        if mission.goal_xy_m is None:
            raise ValueError("point_to_point needs a goal (route.goal_xy_m)")
        x, y, yaw = start_xy_yaw
        starts = vector_map.node_xy(vector_map.lane_bnid)
        ends = vector_map.node_xy(vector_map.lane_fnid)
        facing = np.cos(vector_map.dt_dir_rad - yaw) > 0.0
        d_start = np.linalg.norm(starts - np.array([x, y]), axis=1)
        d_start[~facing] = np.inf
        first = int(np.argmin(d_start))
        d_goal = np.linalg.norm(ends - np.array(mission.goal_xy_m), axis=1)
        best: list[int] | None = None
        best_length = np.inf
        for last in np.argsort(d_goal)[:4]:  # the goal's nearest lanes, both directions
            try:
                chain = vector_map.shortest_lanes(first, int(last))
            except ValueError:
                continue
            length = float(np.sum(vector_map.lane_span_m()[chain]))
            if best is None or length < best_length:
                best, best_length = chain, length
        if best is None:
            raise ValueError(f"goal {mission.goal_xy_m} cannot be reached on the map's lanes")
        return _path_of(vector_map, best, self.context)


def _path_of(vector_map: VectorMap, lanes: list[int], context: NavContext) -> PlannedPath:
    xy, in_turn = vector_map.lane_polyline(lanes)
    return PlannedPath.from_polyline(
        xy,
        in_turn,
        min(context.cruise_speed_mps, context.max_speed_mps),
        min(context.turn_speed_mps, context.max_speed_mps),
        BRAKING_FRACTION * context.max_accel_mps2,
    )
