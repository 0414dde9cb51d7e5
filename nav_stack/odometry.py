"""Dead reckoning from wheel encoders with the differential-drive model."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from nav_stack.messages import WheelOdometry


def integrate_wheel_odometry(
    messages: Sequence[WheelOdometry],
    start_xy_yaw: tuple[float, float, float] = (0.0, 0.0, 0.0),
    track_m: float | None = None,
) -> np.ndarray:
    """Integrate encoder counts into a planar trajectory.

    Each side's travel is the mean of its two wheels; the yaw change is the difference of
    the sides over the track. With the geometric track a skid-steer robot's turns come out
    too sharp (its wheels slip); pass an effective ``track_m`` to calibrate.

    Args:
        messages: Encoder messages in stamp order.
        start_xy_yaw: Pose at the first message.
        track_m: Track to use; defaults to each message's nominal track.

    Returns:
        (N, 4) rows of stamp, x, y, yaw.
    """
    x, y, yaw = start_xy_yaw
    out = [(messages[0].stamp_s, x, y, yaw)] if messages else []
    for previous, current in itertools.pairwise(messages):
        travel = current.travel_m_since(previous)
        left, right = 0.5 * (travel[0] + travel[2]), 0.5 * (travel[1] + travel[3])
        track = current.track_m if track_m is None else track_m
        distance, turn = 0.5 * (left + right), (right - left) / track
        x += distance * np.cos(yaw + 0.5 * turn)
        y += distance * np.sin(yaw + 0.5 * turn)
        yaw += turn
        out.append((current.stamp_s, x, y, yaw))
    return np.array(out).reshape(-1, 4)


def forward_speed_mps(
    message: WheelOdometry, previous: WheelOdometry, max_speed_mps: float
) -> float | None:
    """The body's forward speed from two encoder messages, or None if they cannot be right.

    Each side's wheels are driven alike, so they turn alike; the forward speed is the mean of
    the four. None when a wheel turned faster than twice the robot's top speed (a count jump:
    a stream that was frozen catching up, a glitch) or when the two wheels of a side disagree
    by more than 0.1 m/s and a third of the faster (one encoder not counting: a stuck sensor,
    a cut wire), since which of the two is right cannot be told from the counts.
    """
    dt = message.stamp_s - previous.stamp_s
    if not dt > 0.0:
        return None
    speeds = message.travel_m_since(previous) / dt
    if not np.all(np.isfinite(speeds)) or np.max(np.abs(speeds)) > 2.0 * max_speed_mps:
        return None
    for a, b in ((speeds[0], speeds[2]), (speeds[1], speeds[3])):
        if abs(a - b) > max(0.1, abs(a) / 3.0, abs(b) / 3.0):
            return None
    return float(np.mean(speeds))
