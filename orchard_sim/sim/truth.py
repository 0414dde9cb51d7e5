"""Ground truth of a run, recorded at the control rate. For scoring only, never the nav stack."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nav_stack.atomic_io import atomic_file
from nav_stack.geometry import quat_yaw_rad


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """The robot's true motion at base_link (the chassis-box centre).

    Attributes:
        time_s: (N,) simulation time.
        position_m: (N, 3) world ENU.
        quat_wxyz: (N, 4) orientation of base_link in the world.
        linear_velocity_mps: (N, 3) world frame.
        angular_velocity_radps: (N, 3) body frame.
        linear_acceleration_mps2: (N, 3) world frame, without gravity.
        wheel_speeds_radps: (N, 4) front-left, front-right, rear-left, rear-right.
    """

    time_s: np.ndarray
    position_m: np.ndarray
    quat_wxyz: np.ndarray
    linear_velocity_mps: np.ndarray
    angular_velocity_radps: np.ndarray
    linear_acceleration_mps2: np.ndarray
    wheel_speeds_radps: np.ndarray

    def __len__(self) -> int:
        return len(self.time_s)

    def yaw_rad(self) -> np.ndarray:
        """Heading of the robot's x axis in the world, radians (unwrapped)."""
        return np.unwrap(quat_yaw_rad(self.quat_wxyz))

    def distance_m(self) -> float:
        """Horizontal distance travelled."""
        return float(np.linalg.norm(np.diff(self.position_m[:, :2], axis=0), axis=1).sum())

    def write_tum(self, path: str | Path) -> None:
        """Write the trajectory as TUM text: ``t x y z qx qy qz qw`` (atomically)."""
        write_tum(path, self.time_s, self.position_m, self.quat_wxyz)

    def save_npz(self, path: str | Path) -> None:
        """Write every field to a NumPy archive."""
        path = Path(path)
        with atomic_file(path) as tmp:
            np.savez(tmp, **{name: getattr(self, name) for name in self.__dataclass_fields__})

    @classmethod
    def load_npz(cls, path: str | Path) -> GroundTruth:
        """Read an archive written by :meth:`save_npz`."""
        with np.load(path) as data:
            return cls(**{name: data[name] for name in cls.__dataclass_fields__})


def write_tum(
    path: str | Path, time_s: np.ndarray, position_m: np.ndarray, quat_wxyz: np.ndarray
) -> None:
    """Write a trajectory as TUM text: ``t x y z qx qy qz qw`` (atomically)."""
    q = np.asarray(quat_wxyz).reshape(-1, 4)
    table = np.column_stack(
        [
            np.asarray(time_s),
            np.asarray(position_m).reshape(-1, 3),
            q[:, 1],
            q[:, 2],
            q[:, 3],
            q[:, 0],
        ]
    )
    _write_atomic(path, table, "%.6f")


def _write_atomic(path: str | Path, table: np.ndarray, fmt: str) -> None:
    path = Path(path)
    with atomic_file(path) as tmp:
        np.savetxt(tmp, table, fmt=fmt)


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a TUM trajectory: time (N,), position (N, 3), quaternion (N, 4) as w, x, y, z."""
    table = np.atleast_2d(np.loadtxt(path))
    quat_wxyz = np.column_stack([table[:, 7], table[:, 4:7]])
    return table[:, 0], table[:, 1:4], quat_wxyz


class TruthRecorder:
    """Accumulates ground-truth samples and freezes them into a :class:`GroundTruth`."""

    def __init__(self) -> None:
        self._rows: list[np.ndarray] = []

    def append(
        self,
        time_s: float,
        position_m: np.ndarray,
        quat_wxyz: np.ndarray,
        linear_velocity_mps: np.ndarray,
        angular_velocity_radps: np.ndarray,
        linear_acceleration_mps2: np.ndarray,
        wheel_speeds_radps: np.ndarray,
    ) -> None:
        """Record one sample (arrays are copied)."""
        self._rows.append(
            np.concatenate(
                [
                    [time_s],
                    position_m,
                    quat_wxyz,
                    linear_velocity_mps,
                    angular_velocity_radps,
                    linear_acceleration_mps2,
                    wheel_speeds_radps,
                ]
            )
        )

    def freeze(self) -> GroundTruth:
        """Everything recorded so far."""
        table = np.array(self._rows).reshape(-1, 21)
        return GroundTruth(
            time_s=table[:, 0],
            position_m=table[:, 1:4],
            quat_wxyz=table[:, 4:8],
            linear_velocity_mps=table[:, 8:11],
            angular_velocity_radps=table[:, 11:14],
            linear_acceleration_mps2=table[:, 14:17],
            wheel_speeds_radps=table[:, 17:21],
        )
