"""AgileX Scout 2.0: dimensions and where its model and mount points are.

The MJCF lives in ``assets/scout/`` (``robot.xml``, included by ``scene.xml``). The numbers
here are the ones the Python side needs; the test suite checks they match the MJCF.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROBOT_PREFIX = "scout/"
"""Prefix of every robot element's name once attached to an orchard model."""

RIDE_HEIGHT_M = 0.2425
"""Height of base_link (the chassis-box centre) above flat ground at rest."""

WHEEL_NAMES = ("front_left", "front_right", "rear_left", "rear_right")
"""Order of wheels in actuator, joint and wheel-speed arrays."""

SITE_NAMES = ("imu", "lidar", "gnss_antenna", "front_camera", "left_camera", "right_camera")


@dataclass(frozen=True)
class ScoutGeometry:
    """Fixed dimensions of the Scout 2.0 (metres, kilograms)."""

    length_m: float = 0.93
    width_m: float = 0.70
    height_m: float = 0.35
    wheelbase_m: float = 0.498
    track_m: float = 0.582
    wheel_radius_m: float = 0.165
    mass_kg: float = 62.0
    top_speed_mps: float = 1.5


SCOUT = ScoutGeometry()


def assets_dir() -> Path:
    """The repository's ``assets/`` folder (override with ``ORCHARD_SIM_ASSETS``)."""
    override = os.environ.get("ORCHARD_SIM_ASSETS")
    if override:
        return Path(override)
    return Path(__file__).resolve().parents[2] / "assets"


def robot_xml_path() -> Path:
    """Path of the Scout's ``robot.xml``."""
    return assets_dir() / "scout" / "robot.xml"


def scene_xml_path() -> Path:
    """Path of the stand-alone ``scene.xml`` (flat ground, light, robot)."""
    return assets_dir() / "scout" / "scene.xml"


def chassis_gaps_m(
    offsets_xy_m: np.ndarray, yaw_rad: float, length_m: float, width_m: float
) -> np.ndarray:
    """Distance of points to the chassis rectangle turned by ``yaw_rad`` (0 inside it).

    The points are offsets from the chassis centre, world x, y (N, 2).
    """
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    d = offsets_xy_m
    local_x = np.abs(c * d[:, 0] + s * d[:, 1]) - 0.5 * length_m
    local_y = np.abs(-s * d[:, 0] + c * d[:, 1]) - 0.5 * width_m
    return np.hypot(np.maximum(local_x, 0.0), np.maximum(local_y, 0.0))
