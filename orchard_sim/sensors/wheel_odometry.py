"""Wheel encoders: cumulative ticks of each wheel's true rotation, quantised.

On a skid-steer robot the wheels slip sideways and along in every turn, so odometry
integrated from these ticks with the geometric track shows the real slip error the
navigation stack has to live with.
"""

from __future__ import annotations

import numpy as np

from nav_stack.messages import WheelOdometry
from orchard_sim.config import WheelOdometryConfig
from orchard_sim.robot.scout import ROBOT_PREFIX, SCOUT, WHEEL_NAMES
from orchard_sim.sensors.base import SensorBase, SensorContext


class WheelEncoders(SensorBase):
    """Quadrature encoders on the four wheel joints.

    Args:
        cfg: Wheel-odometry section of the scenario.
        wheel_qpos_adr: qpos addresses of the wheel hinges (front-left, front-right,
            rear-left, rear-right).
    """

    name = "wheel_odometry"

    def __init__(self, cfg: WheelOdometryConfig, wheel_qpos_adr: np.ndarray) -> None:
        self.cfg = cfg
        self.rate_hz = cfg.rate_hz
        self.latency_s = cfg.latency_s
        self.wheel_qpos_adr = wheel_qpos_adr

    @classmethod
    def for_model(cls, cfg: WheelOdometryConfig, model: object) -> WheelEncoders:
        """Encoders on the Scout's wheel joints of a compiled model."""
        adr = np.array(
            [
                model.joint(f"{ROBOT_PREFIX}wheel_{n}").qposadr[0]  # type: ignore[attr-defined]
                for n in WHEEL_NAMES
            ]
        )
        return cls(cfg, adr)

    def reset(self, rng: np.random.Generator) -> None:
        """Nothing to draw: counts start at zero with the wheel joints at reset."""

    def measure(self, state: SensorContext, rng: np.random.Generator) -> WheelOdometry:
        """Counts at ``state.stamp_s`` (a control-rate multiple: the state is exact)."""
        turns = state.data.qpos[self.wheel_qpos_adr] / (2.0 * np.pi)
        ticks = np.floor(turns * self.cfg.ticks_per_revolution).astype(np.int64)
        return WheelOdometry(
            state.stamp_s, ticks, self.cfg.ticks_per_revolution, SCOUT.wheel_radius_m, SCOUT.track_m
        )
