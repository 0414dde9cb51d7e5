"""A scripted route through the alleys, and the driver that follows it on ground truth.

Until a navigation stack drives the robot, a run follows this route: down the first alley,
a U-turn in the headland into the next, and so on. The :class:`ScriptedDriver` is the
simulator's autopilot (like CARLA's): it steers by pure pursuit on the *true* pose, so it is
a test driver for the world and the physics, not a navigation method.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from orchard_sim.config import RobotConfig, RouteConfig
from orchard_sim.robot.drive import Twist
from orchard_sim.world.layout import OrchardLayout

PATH_SPACING_M = 0.1
MAX_TURN_RADIUS_M = 3.0


@dataclass(frozen=True, eq=False)
class Route:
    """A path sampled every ~0.1 m.

    Attributes:
        points_xy_m: (N, 2) world points.
        in_turn: (N,) True on headland turns.
        arc_length_m: (N,) distance from the start.
    """

    points_xy_m: np.ndarray
    in_turn: np.ndarray
    arc_length_m: np.ndarray

    @property
    def start_xy_yaw(self) -> tuple[float, float, float]:
        """Start position and the direction of the first segment."""
        d = self.points_xy_m[1] - self.points_xy_m[0]
        x, y = self.points_xy_m[0]
        return (float(x), float(y), float(np.arctan2(d[1], d[0])))

    @property
    def length_m(self) -> float:
        """Total length."""
        return float(self.arc_length_m[-1])


def _densify(points: np.ndarray, spacing_m: float = PATH_SPACING_M) -> np.ndarray:
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    n = max(2, int(np.ceil(arc[-1] / spacing_m)) + 1)
    s = np.linspace(0.0, arc[-1], n)
    return np.column_stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])])


def u_turn(end_xy: np.ndarray, heading_rad: float, target_xy: np.ndarray) -> np.ndarray:
    """Headland turn from the end of one alley into the start of another, driven back.

    Straight on until level with the farther of the two row ends, a quarter circle, a straight
    crossing if the alleys are more than two radii apart, a quarter circle, and straight back
    to ``target_xy``. The radius is half the lateral distance, at most 3 m.
    """
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    to_local = np.array([[c, s], [-s, c]])
    dx, dy = to_local @ (target_xy - end_xy)
    side = 1.0 if dy >= 0 else -1.0
    lateral = abs(dy)
    radius = min(0.5 * lateral, MAX_TURN_RADIUS_M)
    x_turn = max(0.0, dx)
    a = np.linspace(-0.5 * np.pi, 0.0, 16)
    b = np.linspace(0.0, 0.5 * np.pi, 16)
    first = np.column_stack([x_turn + radius * np.cos(a), radius + radius * np.sin(a)])
    second = np.column_stack([x_turn + radius * np.cos(b), lateral - radius + radius * np.sin(b)])
    local = np.vstack([[0.0, 0.0], first, second, [dx, lateral]])
    local[:, 1] *= side
    return end_xy + local @ to_local


def build_route(layout: OrchardLayout, cfg: RouteConfig) -> Route:
    """The serpentine route through the alleys named in ``cfg.alleys``.

    Alleys are driven alternately along and against their lane direction, with a U-turn in
    the headland between consecutive alleys.
    """
    pieces: list[tuple[np.ndarray, bool]] = []
    for k, alley in enumerate(cfg.alleys):
        lane = layout.lanes[alley].points_xy_m
        lane = lane if k % 2 == 0 else lane[::-1]
        if pieces:
            prev = pieces[-1][0]
            d = prev[-1] - prev[-2]
            headland = u_turn(prev[-1], float(np.arctan2(d[1], d[0])), lane[0])
            pieces.append((_densify(headland), True))
        pieces.append((_densify(lane), False))
    points = [pieces[0][0]]
    in_turn = [np.full(len(pieces[0][0]), pieces[0][1])]
    for pts, is_turn in pieces[1:]:
        points.append(pts[1:])
        in_turn.append(np.full(len(pts) - 1, is_turn))
    xy = np.concatenate(points)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    return Route(xy, np.concatenate(in_turn), arc)


class ScriptedDriver:
    """Pure pursuit on the true pose along a :class:`Route`; slows down for turns.

    Args:
        route: The path.
        robot: Cruise and turn speeds.
        lookahead_m: Distance of the pursued point ahead of the closest path point.
    """

    def __init__(self, route: Route, robot: RobotConfig, lookahead_m: float) -> None:
        self.route = route
        self.robot = robot
        self.lookahead_m = lookahead_m
        self._index = 0
        self.finished = False

    def command(self, xy_m: np.ndarray, yaw_rad: float) -> Twist:
        """The twist for the robot at ``xy_m`` facing ``yaw_rad``."""
        route = self.route
        # Search ahead only, within a window, so the other alley of a U-turn is never chosen.
        window = slice(self._index, min(len(route.points_xy_m), self._index + 60))
        d = np.linalg.norm(route.points_xy_m[window] - xy_m, axis=1)
        self._index = window.start + int(np.argmin(d))
        along = route.arc_length_m[self._index]
        remaining = route.length_m - along
        if remaining < 0.15:
            self.finished = True
            return Twist(0.0, 0.0)
        target_s = min(along + self.lookahead_m, route.length_m)
        target_i = int(np.searchsorted(route.arc_length_m, target_s))
        target_i = min(target_i, len(route.points_xy_m) - 1)
        delta = route.points_xy_m[target_i] - xy_m
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        x_body, y_body = c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1]
        dist2 = max(x_body * x_body + y_body * y_body, 1e-6)
        curvature = 2.0 * y_body / dist2
        upcoming = slice(self._index, min(len(route.in_turn), self._index + 25))
        speed = self.robot.turn_speed_mps if route.in_turn[upcoming].any() else self.robot.speed_mps
        # Arrive gently: never faster than what stops within the remaining distance.
        speed = min(speed, np.sqrt(2.0 * 0.5 * self.robot.max_accel_mps2 * remaining) + 0.05)
        if x_body < 0.0:  # Target behind: turn towards it on the spot.
            return Twist(0.0, float(np.sign(y_body) * self.robot.max_angular_rate_radps))
        return Twist(float(speed), float(speed * curvature))
