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
    empty = Primitives(*(np.zeros((0,) + shape) for shape in ((), (3,), (3,), (4,), (), ())))
    return StaticMesh(combined, category, np.zeros(len(category), dtype=int),
                      np.full(len(category), -1), empty)
