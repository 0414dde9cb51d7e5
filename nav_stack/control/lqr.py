"""LQR path tracking with curvature feed-forward: the NDT study's named next step.

The path-error dynamics of a unicycle at speed ``v``, linearised about the path, are
``d(e_y)/dt = v * e_psi`` and ``d(e_psi)/dt = omega - v * kappa``. With the feed-forward
``v * kappa`` the remainder ``u = omega - v * kappa`` is a discrete LQR on ``(e_y, e_psi)``,
whose gain is solved (scipy's discrete Riccati solver) for the speed and cached per 5 cm/s.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from nav_stack.control.follower import PathFollower
from nav_stack.geometry import wrap_angle
from nav_stack.messages import NavContext
from nav_stack.params import require_positive
from nav_stack.planning.path import PlannedPath


class LqrController(PathFollower):
    """Discrete LQR on lateral and heading error, plus curvature feed-forward.

    Args:
        context: The robot's limits.
        q_lateral: Weight on lateral error (1/m²).
        q_heading: Weight on heading error (1/rad²).
        r_yaw_rate: Weight on the yaw-rate correction (s²/rad²).
        period_s: Control period the gain is solved for.
        preview_m: The reference point is this far ahead of the closest one (compensates the
            robot's response lag).
        goal_tolerance_m: Distance from the end at which the path counts as done.
        max_position_sd_m: Largest stated horizontal SD to drive on (None: never hold; see
            :class:`~nav_stack.control.follower.PathFollower`).
        resume_fraction: The SD must fall below this fraction of the bound to drive again.
    """

    name = "lqr"

    def __init__(
        self,
        context: NavContext,
        q_lateral: float = 4.0,
        q_heading: float = 1.0,
        r_yaw_rate: float = 1.0,
        period_s: float = 0.02,
        preview_m: float = 0.3,
        goal_tolerance_m: float = 0.15,
        max_position_sd_m: float | None = 0.5,
        resume_fraction: float = 0.8,
    ) -> None:
        super().__init__(context, goal_tolerance_m, max_position_sd_m, resume_fraction)
        require_positive(
            q_lateral=q_lateral, q_heading=q_heading, r_yaw_rate=r_yaw_rate, period_s=period_s
        )
        if preview_m < 0:
            raise ValueError(f"preview_m = {preview_m}: must be >= 0")
        self.q = np.diag([q_lateral, q_heading])
        self.r = np.array([[r_yaw_rate]])
        self.period_s = period_s
        self.preview_m = preview_m
        self._gains: dict[int, np.ndarray] = {}

    def gain(self, speed_mps: float) -> np.ndarray:
        """The (1, 2) LQR gain for the speed (cached per 5 cm/s)."""
        key = round(speed_mps / 0.05)
        if key not in self._gains:
            v, dt = max(key * 0.05, 0.05), self.period_s
            a = np.array([[1.0, v * dt], [0.0, 1.0]])
            b = np.array([[0.5 * v * dt * dt], [dt]])
            p = solve_discrete_are(a, b, self.q, self.r)
            self._gains[key] = np.linalg.solve(self.r + b.T @ p @ b, b.T @ p @ a)
        return self._gains[key]

    def steer(
        self, path: PlannedPath, index: int, xy_m: np.ndarray, yaw_rad: float, speed_mps: float
    ) -> tuple[float, float]:
        """Speed and yaw rate from the errors at the reference point."""
        target_s = path.arc_length_m[index] + self.preview_m
        ref = min(int(np.searchsorted(path.arc_length_m, target_s)), len(path.arc_length_m) - 1)
        lateral = path.lateral_error_m(xy_m, ref)
        heading = float(wrap_angle(yaw_rad - path.heading_rad[ref]))
        if abs(heading) > 0.5 * np.pi:  # Facing away: turn on the spot first.
            return 0.0, -float(np.sign(heading)) * self.context.max_angular_rate_radps
        u = -float((self.gain(speed_mps) @ np.array([lateral, heading]))[0])
        return speed_mps, speed_mps * float(path.curvature_per_m[ref]) + u
