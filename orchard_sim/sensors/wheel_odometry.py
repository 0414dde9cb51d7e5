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
        believed_radius_m: The wheel radius the robot believes, which its messages carry.
        missed_count_probability: Probability that a count is lost (field realism).
    """

    name = "wheel_odometry"

    def __init__(
        self,
        cfg: WheelOdometryConfig,
        wheel_qpos_adr: np.ndarray,
        believed_radius_m: float = SCOUT.wheel_radius_m,
        missed_count_probability: float = 0.0,
    ) -> None:
        self.cfg = cfg
        self.rate_hz = cfg.rate_hz
        self.latency_s = cfg.latency_s
        self.wheel_qpos_adr = wheel_qpos_adr
        self.believed_radius_m = believed_radius_m
        self.missed_count_probability = missed_count_probability
        self._missed = np.zeros(4, dtype=np.int64)
        self._last_counts = np.zeros(4, dtype=np.int64)

    @classmethod
    def for_model(
        cls,
        cfg: WheelOdometryConfig,
        model: object,
        believed_radius_m: float = SCOUT.wheel_radius_m,
        missed_count_probability: float = 0.0,
    ) -> WheelEncoders:
        """Encoders on the Scout's wheel joints of a compiled model."""
        adr = np.array(
            [
                model.joint(f"{ROBOT_PREFIX}wheel_{n}").qposadr[0]  # type: ignore[attr-defined]
                for n in WHEEL_NAMES
            ]
        )
        return cls(cfg, adr, believed_radius_m, missed_count_probability)

    def reset(self, rng: np.random.Generator) -> None:
        """Counts start at zero with the wheel joints at reset."""
        self._missed[:] = 0
        self._last_counts[:] = 0

    def measure(self, state: SensorContext, rng: np.random.Generator) -> WheelOdometry:
        """Counts at ``state.stamp_s`` (a control-rate multiple: the state is exact)."""
        turns = state.data.qpos[self.wheel_qpos_adr] / (2.0 * np.pi)
        ticks = np.floor(turns * self.cfg.ticks_per_revolution).astype(np.int64)
        if self.missed_count_probability > 0.0:
            step = ticks - self._last_counts
            self._last_counts = ticks
            lost = rng.binomial(np.abs(step), self.missed_count_probability)
            self._missed += np.sign(step) * lost
            ticks = ticks - self._missed
        return WheelOdometry(
            state.stamp_s,
            ticks,
            self.cfg.ticks_per_revolution,
            self.believed_radius_m,
            SCOUT.track_m,
        )
