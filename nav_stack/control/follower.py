"""What every path follower shares: progress along the path, speed, limits, stopping."""

from __future__ import annotations

import numpy as np

from nav_stack.messages import NavContext, PoseEstimate, TwistCommand
from nav_stack.planning.path import PlannedPath

SEARCH_WINDOW_M = 6.0
"""The closest path point is looked for this far ahead of the last one (never behind), so the
other alley of a U-turn is never taken for the current one."""

CREEP_SPEED_MPS = 0.1
"""Lowest speed while the end is not yet reached (the profile reaches zero at the end)."""


class PathFollower:
    """Base of the controllers: tracks progress and applies the robot's limits.

    Subclasses implement :meth:`steer`. A follower stops (zero twist) when it has no estimate,
    when the localizer says it is ``lost``, and at the end of the path.

    Args:
        context: The robot's limits.
        goal_tolerance_m: Distance from the end at which the path counts as done.
    """

    name = "path_follower"

    def __init__(self, context: NavContext, goal_tolerance_m: float = 0.15) -> None:
        if goal_tolerance_m <= 0:
            raise ValueError(f"goal_tolerance_m = {goal_tolerance_m}: must be > 0")
        self.context = context
        self.goal_tolerance_m = goal_tolerance_m
        self.path: PlannedPath | None = None
        self._index = 0
        self._finished = False

    @property
    def finished(self) -> bool:
        """True once the end of the path is reached."""
        return self._finished

    def reset(self, path: PlannedPath) -> None:
        """Start following ``path`` from its beginning."""
        self.path = path
        self._index = 0
        self._finished = False

    def command(self, estimate: PoseEstimate | None, stamp_s: float) -> TwistCommand:
        """The twist for now, within the speed and yaw-rate limits."""
        path = self.path
        if path is None or self._finished or estimate is None or estimate.mode == "lost":
            return TwistCommand(stamp_s, 0.0, 0.0)
        xy = np.asarray(estimate.position_m[:2], dtype=float)
        if not np.all(np.isfinite(xy)):
            return TwistCommand(stamp_s, 0.0, 0.0)
        window = int(SEARCH_WINDOW_M / max(path.arc_length_m[1] - path.arc_length_m[0], 1e-3))
        self._index = path.project(xy, self._index, window)
        remaining = path.length_m - path.arc_length_m[self._index]
        end_distance = float(np.linalg.norm(path.points_xy_m[-1] - xy))
        if remaining < self.goal_tolerance_m and end_distance < 2.0 * self.goal_tolerance_m + 0.1:
            self._finished = True
            return TwistCommand(stamp_s, 0.0, 0.0)
        speed = max(float(path.speed_mps[self._index]), CREEP_SPEED_MPS)
        speed = min(speed, self.context.max_speed_mps)
        linear, angular = self.steer(path, self._index, xy, estimate.yaw_rad, speed)
        limit = self.context.max_angular_rate_radps
        if abs(angular) > limit:
            # Keep the curvature: slow down rather than leave the path.
            if abs(linear) > 1e-9:
                linear *= limit / abs(angular)
            angular = float(np.sign(angular) * limit)
        return TwistCommand(stamp_s, float(linear), float(angular))

    def steer(
        self, path: PlannedPath, index: int, xy_m: np.ndarray, yaw_rad: float, speed_mps: float
    ) -> tuple[float, float]:
        """Linear and angular velocity at path point ``index``; implemented by subclasses."""
        raise NotImplementedError
