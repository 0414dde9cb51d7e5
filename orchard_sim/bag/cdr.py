"""CDR bytes of the bag's most frequent messages, packed directly (no message objects).

A run's bag holds ~650 messages per simulated second, most of them small and of five types
(``sensor_msgs/Imu`` and ``MagneticField`` at 200 Hz, ``rosgraph_msgs/Clock``,
``nav_msgs/Odometry`` and ``tf2_msgs/TFMessage`` every control period). Building a
``rosbags`` message object and serialising it costs 30-60 us each; packing the same bytes
here costs a few. The bytes are those ``rosbags``' ``serialize_cdr`` gives the message of
:mod:`orchard_sim.bag.ros` (a test compares them for every type): little-endian CDR
(encapsulation ``00 01 00 00``), each primitive aligned to its size from the start of the
payload, strings as a uint32 length with the NUL counted, fixed arrays without a length.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from nav_stack.geometry import quat_to_matrix, unit_quat
from nav_stack.messages import Extrinsics, ImuSample

_ENCAPSULATION = b"\x00\x01\x00\x00"
_NO_ORIENTATION = np.zeros(9)
_NO_ORIENTATION[0] = -1.0  # REP-145: the IMU gives no orientation
_ZERO9 = np.zeros(9)
_ZERO36 = np.zeros(36)


class CdrBuffer:
    """Appends CDR primitives to a payload, aligned from its start (after the encapsulation)."""

    __slots__ = ("data",)

    def __init__(self) -> None:
        self.data = bytearray(_ENCAPSULATION)

    def _align(self, size: int) -> None:
        pad = -(len(self.data) - 4) % size
        if pad:
            self.data += bytes(pad)

    def time(self, ns: int) -> None:
        """``builtin_interfaces/Time`` of whole nanoseconds."""
        self._align(4)
        self.data += struct.pack("<iI", ns // 1_000_000_000, ns % 1_000_000_000)

    def string(self, text: str) -> None:
        """A string: uint32 length (with its NUL), the bytes, the NUL."""
        raw = text.encode()
        self._align(4)
        self.data += struct.pack("<I", len(raw) + 1)
        self.data += raw
        self.data += b"\x00"

    def uint32(self, value: int) -> None:
        """A uint32 (a sequence's length)."""
        self._align(4)
        self.data += struct.pack("<I", value)

    def doubles(self, values: np.ndarray | Sequence[float]) -> None:
        """float64 values (a fixed array, or consecutive fields)."""
        self._align(8)
        self.data += np.asarray(values, dtype="<f8").tobytes()

    def header(self, ns: int, frame_id: str) -> None:
        """``std_msgs/Header``."""
        self.time(ns)
        self.string(frame_id)

    def bytes(self) -> bytes:
        """The message."""
        return bytes(self.data)


def stamp_ns(stamp_s: float) -> int:
    """Whole nanoseconds of a stamp (as :func:`orchard_sim.bag.ros.ros_time` rounds it)."""
    return round(stamp_s * 1e9)


def _xyzw(q_wxyz: np.ndarray) -> list[float]:
    w, x, y, z = (float(c) for c in q_wxyz)
    return [x, y, z, w]


def imu(sample: ImuSample, frame_id: str) -> tuple[bytes, bytes]:
    """``sensor_msgs/Imu`` and ``sensor_msgs/MagneticField`` of one sample."""
    ns = stamp_ns(sample.stamp_s)
    out = CdrBuffer()
    out.header(ns, frame_id)
    out.doubles(
        np.concatenate(
            [
                [0.0, 0.0, 0.0, 1.0],
                _NO_ORIENTATION,
                np.asarray(sample.angular_velocity_radps, float),
                _ZERO9,
                np.asarray(sample.specific_force_mps2, float),
                _ZERO9,
            ]
        )
    )
    magnetic = CdrBuffer()
    magnetic.header(ns, frame_id)
    magnetic.doubles(np.concatenate([np.asarray(sample.magnetic_field_t, float), _ZERO9]))
    return out.bytes(), magnetic.bytes()


def clock(time_s: float) -> bytes:
    """``rosgraph_msgs/Clock``."""
    out = CdrBuffer()
    out.time(stamp_ns(time_s))
    return out.bytes()


def odometry(
    stamp_s: float,
    child_frame: str,
    position_m: np.ndarray,
    q_wxyz: np.ndarray,
    velocity_world_mps: np.ndarray,
    angular_velocity_body_radps: np.ndarray | None = None,
    covariance: np.ndarray | None = None,
) -> bytes:
    """``nav_msgs/Odometry`` in ``map`` (as :func:`orchard_sim.bag.ros.odometry`)."""
    rotation = quat_to_matrix(unit_quat(q_wxyz))
    linear = rotation.T @ np.asarray(velocity_world_mps, float)
    angular = (
        np.zeros(3)
        if angular_velocity_body_radps is None
        else np.asarray(angular_velocity_body_radps, float)
    )
    pose_cov = _ZERO36 if covariance is None else np.asarray(covariance, float).reshape(36)
    out = CdrBuffer()
    out.header(stamp_ns(stamp_s), "map")
    out.string(child_frame)
    out.doubles(
        np.concatenate(
            [
                np.asarray(position_m, float)[:3],
                _xyzw(q_wxyz),
                pose_cov,
                [float(v) for v in linear],
                [float(v) for v in angular],
                _ZERO36,
            ]
        )
    )
    return out.bytes()


def tf_message(transforms: Sequence[tuple[float, str, str, Extrinsics]]) -> bytes:
    """``tf2_msgs/TFMessage`` of (stamp, parent, child, pose of child in parent)."""
    out = CdrBuffer()
    out.uint32(len(transforms))
    for stamp_s, parent, child, pose in transforms:
        out.header(stamp_ns(stamp_s), parent)
        out.string(child)
        out.doubles([*np.asarray(pose.translation_m, float)[:3], *_xyzw(pose.quat_wxyz)])
    return out.bytes()
