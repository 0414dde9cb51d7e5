"""Frozen sensor streams: a driver that keeps publishing its last reading with fresh stamps.

A real sensor's readings differ from one message to the next even at a standstill: the IMU's
and the LiDAR's noise, and a GNSS receiver's, move the last digits of every reading. A
message whose readings all equal its predecessor's bit for bit is therefore not a reading
but a repeat (a hung driver, a stalled serial link, a bridge republishing its cache), and
a localizer that takes it integrates a motion, a scan or a position from the past: a frozen
LiDAR pulled NDT back onto the frozen sweep 1.8-3.9 m behind the robot while it claimed
``lidar``; a frozen RTK fix moved it 3.6 m. Localizers drop such messages (the stream is
then absent, and their timeouts say so).

Wheel encoders are not checked: at rest their counts repeat legitimately. Fixes without a
solution carry no reading to repeat. This needs the sensors' noise: a simulated IMU with
every noise source set to zero repeats itself at a standstill and would be taken for frozen.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nav_stack.messages import FixQuality, GnssFix, ImuSample, LidarScan


def _readings(message: Any) -> tuple[Any, ...] | None:
    """What a message measured (None: a message kind that is not checked)."""
    if isinstance(message, ImuSample):
        return (
            message.specific_force_mps2,
            message.angular_velocity_radps,
            message.magnetic_field_t,
        )
    if isinstance(message, LidarScan):
        return (message.range_m, message.azimuth_rad, message.ring)
    if isinstance(message, GnssFix):
        if message.quality == FixQuality.NONE:
            return None
        return (message.latitude_deg, message.longitude_deg, message.height_m)
    return None


class FrozenStreams:
    """Tells, message by message, whether one repeats its stream's previous reading."""

    def __init__(self) -> None:
        self._last: dict[type, tuple[Any, ...]] = {}
        self.repeats = 0
        """Messages found to be repeats so far."""

    def is_repeat(self, message: Any) -> bool:
        """True if ``message`` measured exactly what the previous one of its kind did."""
        readings = _readings(message)
        if readings is None:
            return False
        kind = type(message)
        last = self._last.get(kind)
        self._last[kind] = readings
        if last is None or not all(
            np.array_equal(a, b) for a, b in zip(readings, last, strict=True)
        ):
            return False
        if isinstance(message, LidarScan) and len(message.range_m) == 0:
            return False  # an empty sweep is a blackout, not a repeat
        self.repeats += 1
        return True
