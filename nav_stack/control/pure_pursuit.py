"""Pure pursuit, as in the NDT study: steer on the arc through a look-ahead point."""

from __future__ import annotations

import numpy as np

from nav_stack.control.follower import PathFollower
from nav_stack.geometry import wrap_angle
from nav_stack.messages import NavContext
from nav_stack.params import require_positive
from nav_stack.planning.path import PlannedPath


class PurePursuit(PathFollower):
    """Pure pursuit on a planned path.

    The look-ahead point is the first path point at least ``L_d`` from the robot beyond its
    closest point; the commanded curvature is ``2 * e_y / L_d**2`` with ``e_y`` the point's
    lateral offset in the body frame (Coulter 1992). ``L_d`` is fixed (``lookahead_m``) or
    scaled with the commanded speed: ``L_d = lookahead_gain_s * v``, clipped to
    ``[min_lookahead_m, max_lookahead_m]``.

    The NDT study found 5.5 m best at 1.0 m/s on its robot. In this simulation a sweep of the
    look-ahead at 1.0 m/s (demo orchard, ``gnss_ins_ekf``) gave mean tracking errors of
    1.8 / 3.2 / 5.2 / 8.1 / 15.1 cm at 1.5 / 2 / 3 / 4 / 5.5 m: the long look-ahead is slow to
    take up the offset left by each headland turn, and the filter's centimetre noise does not
    punish a short one. The default gain is therefore 1.5 s (1.5 m at 1.0 m/s); pass
    ``lookahead_gain_s: 5.5`` (or ``lookahead_m: 5.5``) to run the study's setting.

    A long look-ahead cuts corners: the look-ahead point is therefore never taken beyond the
    first path point whose heading differs from the robot's (estimated) heading by more than
    ``corner_angle_deg`` (but at least ``min_lookahead_m`` ahead), so the robot
    tracks a headland U-turn with a short look-ahead and the alleys with the long one.

    Args:
        context: The robot's limits.
        lookahead_m: Fixed look-ahead; None for speed-scaled.
        lookahead_gain_s: Look-ahead per unit speed.
        min_lookahead_m: Shortest look-ahead (slow driving, U-turns).
        max_lookahead_m: Longest look-ahead.
        corner_angle_deg: Heading change ahead that bounds the look-ahead; 180 disables it.
        goal_tolerance_m: Distance from the end at which the path counts as done.
        max_position_sd_m: Largest stated horizontal SD to drive on (None: never hold; see
            :class:`~nav_stack.control.follower.PathFollower`).
        resume_fraction: The SD must fall below this fraction of the bound to drive again.
    """

    name = "pure_pursuit"

    def __init__(
        self,
        context: NavContext,
        lookahead_m: float | None = None,
        lookahead_gain_s: float = 1.5,
        min_lookahead_m: float = 1.0,
        max_lookahead_m: float = 8.0,
        corner_angle_deg: float = 30.0,
        goal_tolerance_m: float = 0.15,
        max_position_sd_m: float | None = 0.5,
        resume_fraction: float = 0.8,
    ) -> None:
        super().__init__(context, goal_tolerance_m, max_position_sd_m, resume_fraction)
        require_positive(
            lookahead_gain_s=lookahead_gain_s,
            min_lookahead_m=min_lookahead_m,
            max_lookahead_m=max_lookahead_m,
        )
        if lookahead_m is not None and lookahead_m <= 0:
            raise ValueError(f"lookahead_m = {lookahead_m}: must be > 0")
        if min_lookahead_m > max_lookahead_m:
            raise ValueError(f"min_lookahead_m = {min_lookahead_m}: must be <= max_lookahead_m")
        self.lookahead_m = lookahead_m
        self.lookahead_gain_s = lookahead_gain_s
        self.min_lookahead_m = min_lookahead_m
        self.max_lookahead_m = max_lookahead_m
        if not 0.0 < corner_angle_deg <= 180.0:
            raise ValueError(f"corner_angle_deg = {corner_angle_deg}: must be in (0, 180]")
        self.corner_angle_rad = np.radians(corner_angle_deg)

    def lookahead_at(self, speed_mps: float) -> float:
        """The look-ahead distance used at ``speed_mps``."""
        if self.lookahead_m is not None:
            return self.lookahead_m
        return float(
            np.clip(self.lookahead_gain_s * speed_mps, self.min_lookahead_m, self.max_lookahead_m)
        )

    def steer(
        self, path: PlannedPath, index: int, xy_m: np.ndarray, yaw_rad: float, speed_mps: float
    ) -> tuple[float, float]:
        """Speed and yaw rate towards the look-ahead point."""
        lookahead = self.lookahead_at(speed_mps)
        ahead = path.points_xy_m[index:]
        heading_change = np.abs(wrap_angle(path.heading_rad[index:] - yaw_rad))
        turned = heading_change > self.corner_angle_rad
        if turned.any():
            corner = int(np.argmax(turned))
            corner_m = path.arc_length_m[index + corner] - path.arc_length_m[index]
            lookahead = min(lookahead, max(corner_m, self.min_lookahead_m))
        far = np.flatnonzero(np.linalg.norm(ahead - xy_m, axis=1) >= lookahead)
        target = ahead[far[0]] if len(far) else path.points_xy_m[-1]
        delta = target - xy_m
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        x_body, y_body = c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1]
        if x_body <= 0.0:  # The point is behind: turn towards it on the spot.
            return 0.0, float(np.sign(y_body) or 1.0) * self.context.max_angular_rate_radps
        curvature = 2.0 * y_body / max(x_body * x_body + y_body * y_body, 1e-6)
        return speed_mps, speed_mps * curvature
