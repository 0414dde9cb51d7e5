"""A stand-in for the simulator's SensorContext: a sensor pose as a function of time."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from orchard_sim.world.geometry import GeomCategory, Primitives
from orchard_sim.world.mesh import StaticMesh


class PoseTrack:
    """Sensor poses given by ``pose(t) -> (position (3,), rotation (3, 3))``."""

    def __init__(self, pose: Callable[[float], tuple[np.ndarray, np.ndarray]]) -> None:
        self.pose = pose
        self.stamp_s = 0.0

    def site_poses(self, site_name: str, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        poses = [self.pose(float(t)) for t in np.atleast_1d(times_s)]
        return np.array([p for p, _ in poses]), np.array([r for _, r in poses])


def still(position: tuple[float, float, float]) -> PoseTrack:
    return PoseTrack(lambda t: (np.array(position, dtype=float), np.eye(3)))


def mesh_scene(*parts: tuple[trimesh.Trimesh, GeomCategory]) -> StaticMesh:
    """A StaticMesh of a few labelled trimesh parts (no primitives)."""
    meshes = [m for m, _ in parts]
    combined = trimesh.util.concatenate(meshes)
    category = np.concatenate([np.full(len(m.faces), int(c)) for m, c in parts])
    empty = Primitives(*(np.zeros((0, *shape)) for shape in ((), (3,), (3,), (4,), (), ())))
    return StaticMesh(
        combined, category, np.zeros(len(category), dtype=int), np.full(len(category), -1), empty
    )


def drive_open_loop(sensors: dict, commands: list[tuple[float, float, float]]):
    """Drive the Scout open-loop through (seconds, v, omega) segments from a headland start.

    Only the sensors named in ``sensors`` (a scenario ``sensors`` section) are configured;
    LiDAR, GNSS, IMU and encoders are off unless it turns them on.

    Returns:
        The sensor suite (with its log) and the ground truth.
    """
    from orchard_sim.config import Scenario
    from orchard_sim.harness.session import Session
    from orchard_sim.robot.drive import Twist
    from orchard_sim.world.layout import generate_layout

    section = {name: {"enabled": False} for name in ("lidar", "gnss", "imu", "wheel_odometry")}
    for name, cfg in sensors.items():
        section[name] = {"enabled": True, **cfg}
    scenario = Scenario.model_validate(
        {
            "orchard": {"n_rows": 3, "trees_per_row": 6, "headland_width_m": 14.0},
            "sensors": section,
        }
    )
    layout = generate_layout(scenario.orchard, np.random.default_rng(0))
    session = Session(scenario, layout, (-12.0, 3.0, 0.0))  # headland, facing alley 0
    for seconds, v, w in commands:
        for _ in range(round(seconds * 50)):
            session.step(Twist(v, w))
    session.close()
    return session.suite, session.sim.truth()
