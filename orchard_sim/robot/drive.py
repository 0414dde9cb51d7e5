"""Skid-steer drive: a twist command (v, omega) to the four wheel speeds, within limits.

A skid-steer robot has no steering: it turns by driving the left and right wheels at
different speeds and dragging the tyres sideways. The wheel speeds that give a yaw rate
omega are those of a differential drive with an *effective* track wider than the geometric
one (the instantaneous-centre-of-rotation expansion of Mandow et al., 2007); the factor is
``RobotConfig.skid_track_factor``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from orchard_sim.config import RobotConfig
from orchard_sim.robot.scout import SCOUT, ScoutGeometry


@dataclass(frozen=True)
class Twist:
    """Body-frame velocity command: forward speed (m/s) and yaw rate (rad/s, left positive)."""

    linear_mps: float
    angular_radps: float


class SkidSteerDrive:
    """Applies speed, yaw-rate and acceleration limits, then maps to wheel speeds.

    Args:
        cfg: Robot limits from the scenario.
        control_period_s: Time between commands; acceleration limits are per period.
        geometry: Scout dimensions.
    """

    def __init__(
        self, cfg: RobotConfig, control_period_s: float, geometry: ScoutGeometry = SCOUT
    ) -> None:
        self.cfg = cfg
        self.geometry = geometry
        self.control_period_s = control_period_s
        self._current = Twist(0.0, 0.0)

    def reset(self) -> None:
        """Forget the last command (the robot is standing still)."""
        self._current = Twist(0.0, 0.0)

    @property
    def current(self) -> Twist:
        """The limited twist being applied now."""
        return self._current

    def limit(self, command: Twist) -> Twist:
        """The command after speed, yaw-rate and acceleration limits (updates the state)."""
        cfg, dt = self.cfg, self.control_period_s
        v = float(
            np.clip(command.linear_mps, -self.geometry.top_speed_mps, self.geometry.top_speed_mps)
        )
        w = float(
            np.clip(command.angular_radps, -cfg.max_angular_rate_radps, cfg.max_angular_rate_radps)
        )
        dv = cfg.max_accel_mps2 * dt
        dw = cfg.max_angular_accel_radps2 * dt
        v = float(np.clip(v, self._current.linear_mps - dv, self._current.linear_mps + dv))
        w = float(np.clip(w, self._current.angular_radps - dw, self._current.angular_radps + dw))
        self._current = Twist(v, w)
        return self._current

    def wheel_speeds_radps(self, twist: Twist) -> np.ndarray:
        """Wheel angular speeds (front-left, front-right, rear-left, rear-right), rad/s.

        The inside wheels are slowed (not the outside ones sped up beyond the top speed): if a
        side would exceed the top speed, both sides are scaled down together so the turn
        radius v / omega is kept.
        """
        g = self.geometry
        half_track = 0.5 * g.track_m * self.cfg.skid_track_factor
        left = twist.linear_mps - twist.angular_radps * half_track
        right = twist.linear_mps + twist.angular_radps * half_track
        peak = max(abs(left), abs(right))
        if peak > g.top_speed_mps:
            left, right = left * g.top_speed_mps / peak, right * g.top_speed_mps / peak
        return np.array([left, right, left, right]) / g.wheel_radius_m

    def command(self, twist: Twist) -> np.ndarray:
        """Limit a command and return the wheel speeds for it (rad/s)."""
        return self.wheel_speeds_radps(self.limit(twist))
