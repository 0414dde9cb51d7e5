"""What the NDT localizer and the NDT mapper share: scans anchored to the survey frame by RTK.

An embedded :class:`~nav_stack.localization.gnss_ins_ekf.GnssInsEkf` turns RTK fixes into a
map-frame pose to start from; :class:`ScanOdometry` carries the pose between LiDAR sweeps
with the gyro and the wheels; each sweep is deskewed to its end in base_link and handed to
the subclass's ``_scan``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np

from nav_stack.geometry import matrix_to_quat, quat_from_rotvec, quat_multiply, quat_to_matrix
from nav_stack.localization.deskew import deskew, horizontal_range_m
from nav_stack.localization.gnss_ins_ekf import GnssInsEkf
from nav_stack.messages import ImuSample, LidarScan, WheelOdometry
from nav_stack.odometry import forward_speed_mps


class ScanOdometry:
    """The pose carried between scans by the gyro and the wheels' forward speed."""

    def __init__(self) -> None:
        self.position_m = np.zeros(3)
        self.quat_wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        self.speed_mps = 0.0
        self.travel_m = 0.0
        """Distance driven (by the wheels) since construction."""
        self.stamp_s = -np.inf
        self._last_wheels: WheelOdometry | None = None
        self.imu: deque[ImuSample] = deque(maxlen=60)
        self.history: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=200)

    def set(self, position_m: np.ndarray, quat_wxyz: np.ndarray, stamp_s: float) -> None:
        """Put the pose (after a match or an initialisation)."""
        self.position_m = np.array(position_m, dtype=float)
        self.quat_wxyz = np.array(quat_wxyz, dtype=float)
        self.stamp_s = max(self.stamp_s, stamp_s)

    def shift(self, offset_m: np.ndarray) -> None:
        """Move the pose (and the poses it carried since the last sweep) by ``offset_m``."""
        self.position_m = self.position_m + offset_m
        self.history = deque(
            ((stamp, position + offset_m, quat) for stamp, position, quat in self.history),
            maxlen=self.history.maxlen,
        )

    def imu_sample(self, sample: ImuSample, gyro_bias_radps: np.ndarray) -> None:
        """Rotate by the gyro and move by the wheel speed over the sample's interval."""
        if sample.stamp_s <= self.stamp_s and np.isfinite(self.stamp_s):
            return
        self.imu.append(sample)
        if np.isfinite(self.stamp_s):
            dt = min(sample.stamp_s - self.stamp_s, 0.1)
            rate = np.asarray(sample.angular_velocity_radps) - gyro_bias_radps
            rotation = quat_to_matrix(self.quat_wxyz)
            self.position_m = self.position_m + rotation @ np.array([self.speed_mps * dt, 0, 0])
            self.travel_m += abs(self.speed_mps) * dt
            self.quat_wxyz = quat_multiply(self.quat_wxyz, quat_from_rotvec(rate * dt))
            self.quat_wxyz /= np.linalg.norm(self.quat_wxyz)
        self.stamp_s = sample.stamp_s
        self.history.append((self.stamp_s, self.position_m.copy(), self.quat_wxyz.copy()))

    def pose_at(self, stamp_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The carried pose at ``stamp_s`` (the latest at or before it; now if none)."""
        for stamp, position, quat in reversed(self.history):
            if stamp <= stamp_s + 1e-9:
                return position, quat
        return self.position_m, self.quat_wxyz

    def correct(self, stamp_s: float, rotation: np.ndarray, translation_m: np.ndarray) -> None:
        """Put the pose at ``stamp_s`` to (rotation, translation), keeping the motion since.

        A match gives the pose at the end of its sweep; the pose now moves by the same
        correction, so the odometry carried from the sweep's end to now is kept.
        """
        then_p, then_q = self.pose_at(stamp_s)
        then_r = quat_to_matrix(then_q)
        now_r = quat_to_matrix(self.quat_wxyz)
        self.position_m = translation_m + rotation @ (then_r.T @ (self.position_m - then_p))
        self.quat_wxyz = matrix_to_quat(rotation @ then_r.T @ now_r)
        self.history.clear()

    def wheels(self, message: WheelOdometry, max_speed_mps: float) -> None:
        """The mean wheel speed since the previous encoder message.

        Counts that cannot be right (:func:`~nav_stack.odometry.forward_speed_mps`: a jump, a
        side's encoders disagreeing) leave the speed as it was.
        """
        previous = self._last_wheels
        if previous is not None and message.stamp_s <= previous.stamp_s:
            return
        self._last_wheels = message
        if previous is not None:
            speed = forward_speed_mps(message, previous, max_speed_mps)
            if speed is not None:
                self.speed_mps = speed


class RtkAnchoredScans:
    """What the NDT localizer and the NDT mapper share.

    An embedded GNSS/INS filter anchors them to the survey frame, odometry carries the pose
    between sweeps, and sweeps go to ``_scan``. Subclasses set ``self.ekf``,
    ``self.odometry`` and ``self.initialised``.
    """

    ekf: GnssInsEkf
    odometry: ScanOdometry
    initialised: bool
    feeds_ekf: bool = True
    """Whether :meth:`update` feeds ``self.ekf``; False when its owner (a driving localizer)
    feeds it the same messages first."""

    def update(self, message: Any) -> None:
        """Feed the GNSS/INS filter; propagate; handle LiDAR sweeps; start from RTK.

        The filter is fed every message (unless its owner feeds it: :attr:`feeds_ekf`) and
        drops frozen repeats itself; the odometry and the sweeps skip them likewise
        (:mod:`nav_stack.localization.frozen`).
        """
        if self.feeds_ekf:
            self.ekf.update(message)
        if self.ekf.last_was_repeat:
            return
        if isinstance(message, ImuSample):
            if self.ekf.aligned and message.stamp_s == self.ekf.stamp_s:
                # The filter's reading of it: a gyro knock replaced by the recent mean.
                message = replace(message, angular_velocity_radps=self.ekf.gyro_radps.copy())
            self.odometry.imu_sample(message, self.ekf.bg if self.ekf.aligned else np.zeros(3))
        elif isinstance(message, WheelOdometry):
            self.odometry.wheels(message, self.ekf.context.max_speed_mps)
        elif isinstance(message, LidarScan):
            self._scan(message)
        if not self.initialised:
            self._try_initialise()

    def _rtk_start(self) -> bool:
        """Put the odometry on the filter's estimate if it is RTK-fixed; True if it was."""
        estimate = self.ekf.estimate()
        if estimate is None or estimate.mode != "rtk":
            return False
        self.odometry.set(estimate.position_m, estimate.quat_wxyz, estimate.stamp_s)
        self.initialised = True
        return True

    def _try_initialise(self) -> None:
        self._rtk_start()

    def _body_points(self, scan: LidarScan, max_range_m: float) -> np.ndarray:
        """The sweep deskewed to its end in base_link, within ``max_range_m`` horizontally."""
        bias = self.ekf.bg if self.ekf.aligned else None
        body = deskew(scan, list(self.odometry.imu), self.odometry.speed_mps, bias)
        return body[horizontal_range_m(body) < max_range_m]

    def _scan(self, scan: LidarScan) -> None:
        raise NotImplementedError
