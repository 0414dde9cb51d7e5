"""What the robot believes about itself: its spec sheets and its calibration file.

The world side of every sensor is the simulation's: the mounts are the model's sites, the
wheels roll on the model's radius, the magnetometer measures the scenario's field. The belief
side is what a real robot would have been given, and it is the only side that reaches the
navigation stack (through :class:`~nav_stack.messages.NavContext`, the extrinsics inside
messages and the wheel radius in the encoder messages). Under ``realism.profile: ideal`` the
two sides are equal; under ``field`` the belief is off by what a calibration and a spec sheet
leave (:class:`~orchard_sim.config.RealismConfig`). ``calibration.yaml`` in a results folder
is this file, and ``calibration_truth.yaml`` beside it says how far each belief is from the
world.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nav_stack.geometry import matrix_to_quat, quat_to_matrix, unit_quat
from nav_stack.messages import Extrinsics
from orchard_sim.config import Scenario
from orchard_sim.robot.scout import SCOUT
from orchard_sim.seeding import robot_rng

CALIBRATED_SENSORS = ("lidar", "imu", "gnss_antenna", "camera")
"""Sensors whose mount the robot's calibration gives."""


def robot_serial(scenario: Scenario) -> int:
    """The serial of the scenario's robot: ``realism.robot_serial``, else the run's seed."""
    serial = scenario.realism.robot_serial
    return scenario.seed if serial is None else serial


def _rotation_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    # Rodrigues' formula. nav_stack.geometry.quat_from_rotvec + quat_to_matrix give the same
    # rotation to 1e-17, but not bit for bit: the study's committed tables were made with this.
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-15:
        return np.eye(3)
    k = rotvec / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * kx @ kx


@dataclass(frozen=True)
class MountError:
    """How far the believed mount of one sensor is from the true one (in base_link)."""

    translation_m: np.ndarray
    rotation: np.ndarray

    @property
    def angle_deg(self) -> float:
        """Angle of the rotation error."""
        cos = np.clip((np.trace(self.rotation) - 1.0) / 2.0, -1.0, 1.0)
        return float(np.degrees(np.arccos(cos)))

    def believed(self, truth: Extrinsics) -> Extrinsics:
        """The believed extrinsics of a sensor whose true mount is ``truth``."""
        rotation = self.rotation @ quat_to_matrix(unit_quat(np.asarray(truth.quat_wxyz)))
        return Extrinsics(
            np.asarray(truth.translation_m) + self.translation_m, matrix_to_quat(rotation)
        )


@dataclass(frozen=True)
class RobotCalibration:
    """The belief side of the robot: what its calibration file and spec sheets say.

    Attributes:
        mount_errors: Per sensor of :data:`CALIBRATED_SENSORS`, believed minus true mount.
        wheel_radius_m: The rolling radius the robot believes (the spec sheet's).
        true_wheel_radius_m: The radius the wheels roll on (world side, for the record).
        track_m: The geometric track.
        magnetic_field_enu_t: The site's field as the robot's field model gives it.
        true_magnetic_field_enu_t: The field the simulation uses (world side).
    """

    mount_errors: dict[str, MountError] = field(default_factory=dict)
    wheel_radius_m: float = SCOUT.wheel_radius_m
    true_wheel_radius_m: float = SCOUT.wheel_radius_m
    track_m: float = SCOUT.track_m
    magnetic_field_enu_t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    true_magnetic_field_enu_t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def believed(self, sensor: str, truth: Extrinsics) -> Extrinsics:
        """The extrinsics the robot believes for ``sensor`` whose true mount is ``truth``."""
        error = self.mount_errors.get(sensor)
        return truth if error is None else error.believed(truth)

    def as_dict(self) -> dict[str, Any]:
        """The robot's calibration file: only the belief side."""
        return {
            "wheel_radius_m": self.wheel_radius_m,
            "track_m": self.track_m,
            "magnetic_field_enu_t": [float(v) for v in self.magnetic_field_enu_t],
        }

    def truth_dict(self) -> dict[str, Any]:
        """How far each belief is from the world (for scoring and for the record)."""
        return {
            "mount_error": {
                name: {
                    "translation_m": [float(v) for v in e.translation_m],
                    "rotation_deg": e.angle_deg,
                }
                for name, e in self.mount_errors.items()
            },
            "true_wheel_radius_m": self.true_wheel_radius_m,
            "wheel_radius_error": self.wheel_radius_m / self.true_wheel_radius_m - 1.0,
            "true_magnetic_field_enu_t": [float(v) for v in self.true_magnetic_field_enu_t],
        }


def believed_site_field(
    field_enu_t: np.ndarray,
    declination_error_rad: float,
    inclination_error_rad: float,
    intensity_error: float,
) -> np.ndarray:
    """A field model's value for a site whose true field is ``field_enu_t``.

    The model's declination (the horizontal bearing), inclination (the dip below the horizon)
    and intensity differ from the truth by the given errors.
    """
    east, north, up = np.asarray(field_enu_t, dtype=float)
    horizontal = float(np.hypot(east, north))
    intensity = float(np.linalg.norm(field_enu_t))
    bearing = float(np.arctan2(east, north)) + declination_error_rad
    dip = float(np.arctan2(-up, horizontal)) + inclination_error_rad
    total = intensity * (1.0 + intensity_error)
    return total * np.array(
        [np.cos(dip) * np.sin(bearing), np.cos(dip) * np.cos(bearing), -np.sin(dip)]
    )


def robot_calibration(scenario: Scenario) -> RobotCalibration:
    """The robot's calibration for ``scenario``: exact under ideal realism, drawn under field.

    Deterministic in the robot's serial (:func:`robot_serial`): one robot keeps its
    calibration errors across its runs.
    """
    realism = scenario.realism
    serial = robot_serial(scenario)
    true_field = np.asarray(scenario.sensors.imu.magnetic_field_enu_t, dtype=float)
    mounts: dict[str, MountError] = {}
    extrinsics = realism.active("extrinsics")
    if extrinsics is not None:
        rng = robot_rng(serial, "extrinsic calibration")
        for sensor in CALIBRATED_SENSORS:
            offset = extrinsics.translation_sd_m * rng.standard_normal(3)
            rotvec = np.radians(extrinsics.rotation_sd_deg) * rng.standard_normal(3)
            mounts[sensor] = MountError(offset, _rotation_from_rotvec(rotvec))
    radius = SCOUT.wheel_radius_m
    wheels = realism.active("wheels")
    if wheels is not None:
        rng = robot_rng(serial, "tyres")
        radius = radius * (1.0 + wheels.load_deflection) * (1.0 + wheels.radius_sd * rng.normal())
    believed_field = true_field
    imu = realism.active("imu")
    if imu is not None:
        rng = robot_rng(serial, "site field model")
        believed_field = believed_site_field(
            true_field,
            np.radians(imu.site_declination_error_deg) * rng.normal(),
            np.radians(imu.site_inclination_error_deg) * rng.normal(),
            imu.site_intensity_error * rng.normal(),
        )
    return RobotCalibration(
        mount_errors=mounts,
        wheel_radius_m=float(radius),
        true_wheel_radius_m=SCOUT.wheel_radius_m,
        track_m=SCOUT.track_m,
        magnetic_field_enu_t=believed_field,
        true_magnetic_field_enu_t=true_field,
    )
