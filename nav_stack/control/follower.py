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
    when the localizer says it is ``lost``, at the end of the path, and while the estimate's
    own stated uncertainty is too large to drive on: the largest horizontal standard
    deviation of its covariance (the square root of the larger eigenvalue of the x-y block)
    above ``max_position_sd_m``. It drives on again once that falls below
    ``resume_fraction * max_position_sd_m`` (hysteresis, so a covariance that hovers at the
    bound does not make the robot jerk). A localizer in ``gnss`` mode on standalone fixes
    states metres; in an alley whose free width leaves the robot a metre either side, driving
    on such an estimate is what hits trees (issue 17: ``rtk_lost`` for 10 s, 10 collisions).

    Args:
        context: The robot's limits.
        goal_tolerance_m: Distance from the end at which the path counts as done.
        max_position_sd_m: Largest stated horizontal SD to drive on (None: never hold).
        resume_fraction: The SD must fall below this fraction of the bound to drive again.
    """

    name = "path_follower"

    def __init__(
        self,
        context: NavContext,
        goal_tolerance_m: float = 0.15,
        max_position_sd_m: float | None = 0.5,
        resume_fraction: float = 0.8,
    ) -> None:
        if goal_tolerance_m <= 0:
            raise ValueError(f"goal_tolerance_m = {goal_tolerance_m}: must be > 0")
        if max_position_sd_m is not None and not max_position_sd_m > 0:
            raise ValueError(f"max_position_sd_m = {max_position_sd_m}: must be > 0")
        if not 0.0 < resume_fraction <= 1.0:
            raise ValueError(f"resume_fraction = {resume_fraction}: must be in (0, 1]")
        self.context = context
        self.goal_tolerance_m = goal_tolerance_m
        self.max_position_sd_m = max_position_sd_m
        self.resume_fraction = resume_fraction
        self.path: PlannedPath | None = None
        self._index = 0
        self._finished = False
        self._holding = False

    @property
    def holding(self) -> bool:
        """True while the last command was a stop for a lost or too uncertain estimate."""
        return self._holding

    def _too_uncertain(self, estimate: PoseEstimate) -> bool:
        """Whether the estimate's stated horizontal SD is beyond what it may drive on."""
        if self.max_position_sd_m is None:
            return False
        block = np.asarray(estimate.covariance, dtype=float)[:2, :2]
        if not np.all(np.isfinite(block)):
            return True
        sd_m = float(np.sqrt(max(np.linalg.eigvalsh(block)[-1], 0.0)))
        bound = self.max_position_sd_m * (self.resume_fraction if self._holding else 1.0)
        return sd_m > bound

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
        if path is None or self._finished:
            self._holding = False
            return TwistCommand(stamp_s, 0.0, 0.0)
        if estimate is None or estimate.mode == "lost":
            self._holding = True
            return TwistCommand(stamp_s, 0.0, 0.0)
        xy = np.asarray(estimate.position_m[:2], dtype=float)
        # _too_uncertain reads the hold of the last command (hysteresis) before it is replaced.
        self._holding = not np.all(np.isfinite(xy)) or self._too_uncertain(estimate)
        if self._holding:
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
