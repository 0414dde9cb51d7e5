"""What every sensor shares: the true-state view it measures from, and its own random stream.

Sensors never see the nav stack and the nav stack never sees this module: a sensor reads the
true state through :class:`SensorContext` and returns a message of ``nav_stack.messages``.
"""

from __future__ import annotations

from typing import Any, Protocol

import mujoco
import numpy as np

from nav_stack.geometry import quat_to_matrix, unit_quat
from orchard_sim.robot.scout import ROBOT_PREFIX

HISTORY_S = 0.25
"""How far back the context keeps the robot's pose (longer than a LiDAR sweep)."""


class PoseHistory:
    """Ring buffer of base_link poses, one per physics step, with interpolation in time."""

    def __init__(self, physics_step_s: float, span_s: float = HISTORY_S) -> None:
        self.size = int(np.ceil(span_s / physics_step_s)) + 2
        self.time_s = np.full(self.size, -np.inf)
        self.position_m = np.zeros((self.size, 3))
        self.quat_wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (self.size, 1))
        self._next = 0

    def clear(self) -> None:
        """Forget everything."""
        self.time_s[:] = -np.inf
        self._next = 0

    def push(self, time_s: float, position_m: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Record the pose at ``time_s`` (times must increase)."""
        i = self._next % self.size
        self.time_s[i] = time_s
        self.position_m[i] = position_m
        self.quat_wxyz[i] = quat_wxyz
        self._next += 1

    def interpolate(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 3) and rotation matrices (N, 3, 3) at ``times_s``.

        Positions are interpolated linearly, orientations by normalised linear interpolation
        of quaternions (exact to well under a millidegree over one 2 ms step). Times outside
        the buffer take the nearest recorded pose.
        """
        count = min(self._next, self.size)
        order = (self._next - count + np.arange(count)) % self.size
        t, pos, quat = self.time_s[order], self.position_m[order], self.quat_wxyz[order]
        times_s = np.atleast_1d(np.asarray(times_s, dtype=float))
        if count == 1:
            return np.repeat(pos, len(times_s), 0), np.repeat(
                quat_to_matrix(unit_quat(quat)), len(times_s), 0
            )
        hi = np.clip(np.searchsorted(t, times_s), 1, count - 1)
        lo = hi - 1
        w = np.clip((times_s - t[lo]) / (t[hi] - t[lo]), 0.0, 1.0)[:, None]
        p = (1 - w) * pos[lo] + w * pos[hi]
        q_hi = quat[hi] * np.sign(np.sum(quat[lo] * quat[hi], axis=1, keepdims=True))
        q = (1 - w) * quat[lo] + w * q_hi
        return p, quat_to_matrix(unit_quat(q))


class SensorContext:
    """The true state sensors measure: MuJoCo's model and data, and recent robot poses.

    Only the simulator creates one; it is handed to ``Sensor.measure``. Attributes are read
    only for sensors.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, physics_step_s: float, scene: Any = None
    ) -> None:
        self.model = model
        self.data = data
        self.physics_step_s = physics_step_s
        self.scene = scene
        self.poses = PoseHistory(physics_step_s)
        self.base_body = model.body(f"{ROBOT_PREFIX}base_link").id
        root = model.joint(f"{ROBOT_PREFIX}root")
        self._qpos = int(root.qposadr[0])
        self._accel = _sensor_slice(model, f"{ROBOT_PREFIX}imu_accel")
        self._gyro = _sensor_slice(model, f"{ROBOT_PREFIX}imu_gyro")
        # Running integral of (specific force, angular velocity) and its time, for the two
        # latest physics steps: an IMU reading is the mean over its sample interval.
        self.imu_time_s = np.full(2, -np.inf)
        self.imu_integral = np.zeros((2, 6))
        self._site_offsets: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.time_s = 0.0
        self.stamp_s = 0.0
        """The ideal time of the sample being taken (set by the scheduler before ``measure``)."""

    def rebind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Measure ``model`` and ``data`` from now on: a tiled orchard's new physics window.

        The robot's bodies, joints, sites and sensors are the same in every window.
        """
        self.model = model
        self.data = data

    def record(self, time_s: float) -> None:
        """Called by the simulator after every physics step."""
        self.time_s = time_s
        q = self.data.qpos
        self.poses.push(time_s, q[self._qpos : self._qpos + 3], q[self._qpos + 3 : self._qpos + 7])
        # mj_step evaluates sensors at the start of the step: that acceleration and angular
        # velocity act over the whole step just taken.
        sensordata = self.data.sensordata
        self.imu_time_s[0] = self.imu_time_s[1]
        self.imu_integral[0] = self.imu_integral[1]
        self.imu_time_s[1] = time_s
        self.imu_integral[1, :3] += sensordata[self._accel] * self.physics_step_s
        self.imu_integral[1, 3:] += sensordata[self._gyro] * self.physics_step_s

    def imu_integral_at(self, time_s: float) -> np.ndarray:
        """Integral since reset of (specific force, angular velocity) at ``time_s`` (6,).

        Linear within the latest physics step (the sensors are constant over a step), so a
        sample whose ideal time falls between two steps gets the exact integral.
        """
        t0, t1 = self.imu_time_s
        if not np.isfinite(t0) or t1 <= t0:
            return self.imu_integral[1].copy()
        w = (time_s - t0) / (t1 - t0)
        return (1 - w) * self.imu_integral[0] + w * self.imu_integral[1]

    def reset(self, time_s: float = 0.0) -> None:
        """Called by the simulator at reset, after the robot is placed (and mj_forward)."""
        self.poses.clear()
        self.imu_time_s[:] = -np.inf
        self.record(time_s + self.physics_step_s)
        self.poses.clear()
        self.poses.push(
            time_s,
            self.data.qpos[self._qpos : self._qpos + 3],
            self.data.qpos[self._qpos + 3 : self._qpos + 7],
        )
        self.time_s = time_s

    def base_rotation(self) -> np.ndarray:
        """Rotation (3, 3) of base_link in the world at the current physics step."""
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, self.data.qpos[self._qpos + 3 : self._qpos + 7])
        return rotation.reshape(3, 3)

    def site_position_now(self, site_name: str) -> np.ndarray:
        """World position (3,) of a robot site at the current physics step."""
        offset, _ = self.site_offset(site_name)
        return self.data.qpos[self._qpos : self._qpos + 3] + self.base_rotation() @ offset

    def site_offset(self, site_name: str) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) and rotation (3, 3) of a robot site in the base_link frame."""
        if site_name not in self._site_offsets:
            site = self.model.site(f"{ROBOT_PREFIX}{site_name}")
            self._site_offsets[site_name] = (site.pos.copy(), quat_to_matrix(unit_quat(site.quat)))
        return self._site_offsets[site_name]

    def site_poses(self, site_name: str, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, 3) and rotations (N, 3, 3) of a robot site at ``times_s``."""
        offset, rotation = self.site_offset(site_name)
        base_pos, base_rot = self.poses.interpolate(times_s)
        return base_pos + base_rot @ offset, base_rot @ rotation


def _sensor_slice(model: mujoco.MjModel, name: str) -> slice:
    sensor = model.sensor(name)
    return slice(int(sensor.adr[0]), int(sensor.adr[0] + sensor.dim[0]))


class Sensor(Protocol):
    """A sensor: a frozen config, a rate and latency for the scheduler, and ``measure``."""

    name: str
    rate_hz: float
    latency_s: float

    def reset(self, rng: np.random.Generator) -> None:
        """Power-on: draw turn-on biases, clear internal state."""

    def measure(self, state: SensorContext, rng: np.random.Generator) -> Any:
        """The reading at ``state.stamp_s`` (a ``nav_stack.messages`` type), or None."""

    def truth(self) -> Any:
        """What the simulator knows about the last reading (for scoring), or None."""

    def close(self) -> None:
        """Release resources."""


class SensorBase:
    """Defaults for sensors without a truth side channel or resources to release."""

    def truth(self) -> Any:
        """No truth side channel."""
        return None

    def close(self) -> None:
        """Nothing to release."""
