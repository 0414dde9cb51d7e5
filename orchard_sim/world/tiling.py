"""Physics tiles: in a large orchard, MuJoCo holds only the hard geoms around the robot.

MuJoCo's broad phase walks every geom of the model each step (it centres its sweep on the
mean of the moving geoms), so a 20 ha block's 215,000 static geoms cost 170 us a step
against 6 us for 400 trees: 5,200 physics steps/s instead of 26,000 (measured, MuJoCo 4.2).
Leaves, wires and tags never touch the robot (they are rendered and ray cast, not collided),
and of the trunks, arms, posts and brackets only those near the robot can. So a tiled
orchard's physics model holds the hard static geoms whose centres lie in the 3 x 3 square
tiles around the robot's tile, and is compiled again, with the state carried over, when the
robot crosses into another tile (:class:`orchard_sim.sim.loop.Simulation`). LiDAR and GNSS
rays are cast against the whole block (:mod:`orchard_sim.sensors.raycast`), and the camera
renders a model of the whole block.

The results do not change: a geom outside the window is at least a tile away from the robot,
and the geoms in it keep their order, so MuJoCo finds the same contacts in the same order
and steps to the same state, to the bit (``tests/world/test_tiling.py`` drives into a tree
tiled and untiled).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import mujoco
import numpy as np

from orchard_sim.world.build import COLLIDES
from orchard_sim.world.geometry import CAPSULE, Primitives

TILE_M = 20.0
"""Side of a physics tile. Every geom within a tile of the robot is in the physics."""

AUTO_TREES = 2000
"""``sim.physics_tiling: auto`` tiles an orchard of more trees than this."""

ROBOT_REACH_M = 1.0
"""Farther than any part of the Scout is from its base_link (it is 0.93 x 0.70 m)."""


def subset(primitives: Primitives, keep: np.ndarray) -> Primitives:
    """The primitives where ``keep`` (N,) is true, in their order."""
    return Primitives(
        *(getattr(primitives, field.name)[keep] for field in dataclasses.fields(primitives))
    )


def _bound_radius_m(primitives: Primitives) -> np.ndarray:
    """Radius (N,) of a sphere about each primitive's centre that holds it."""
    size = primitives.size
    # Sphere (r), cylinder (r, half-length), box and ellipsoid: the norm of the size bounds it.
    radius = np.linalg.norm(size, axis=1)
    capsule = primitives.kind == CAPSULE
    radius[capsule] = size[capsule, 0] + size[capsule, 1]
    return radius


class PhysicsTiles:
    """Which static geoms the physics model holds as the robot drives (see the module).

    Args:
        primitives: The static scene (:func:`~orchard_sim.world.geometry.static_primitives`).
        tile_m: Side of a tile.

    Raises:
        ValueError: If a hard geom is too big for the tiles to keep it near the robot.
    """

    def __init__(self, primitives: Primitives, tile_m: float = TILE_M) -> None:
        self.tile_m = float(tile_m)
        # The ground is one geom and always in; obstacles that move are bodies of their own.
        hard = np.isin(primitives.category, [int(c) for c in COLLIDES])
        self._hard = subset(primitives, hard)
        reach = float(_bound_radius_m(self._hard).max(initial=0.0)) + ROBOT_REACH_M
        if reach >= self.tile_m:
            raise ValueError(
                f"a hard geom reaches {reach:.1f} m from its centre: tiles of {self.tile_m} m "
                "cannot keep it in the physics when the robot is near it"
            )
        self._tile_ij = np.floor(self._hard.pos_m[:, :2] / self.tile_m).astype(np.int64)

    @property
    def n_hard(self) -> int:
        """Hard static geoms in the whole orchard."""
        return len(self._hard)

    def tile_of(self, xy_m: np.ndarray) -> tuple[int, int]:
        """The tile (i, j) holding the world point ``xy_m``."""
        i, j = np.floor(np.asarray(xy_m, dtype=float)[:2] / self.tile_m).astype(np.int64)
        return int(i), int(j)

    def window(self, tile: tuple[int, int]) -> Primitives:
        """The hard static geoms in the 3 x 3 tiles centred on ``tile``, in scene order."""
        near = np.all(np.abs(self._tile_ij - np.array(tile)) <= 1, axis=1)
        return subset(self._hard, near)


class TiledPhysics:
    """The physics model of the window around the robot, compiled again as it moves.

    Args:
        tiles: The orchard's tiles.
        compile_window: Compiles the orchard and the robot with only the given static geoms
            (the same start pose every time, so every window has the same ``qpos0``).
    """

    def __init__(
        self, tiles: PhysicsTiles, compile_window: Callable[[Primitives], mujoco.MjModel]
    ) -> None:
        self.tiles = tiles
        self._compile = compile_window
        self.tile: tuple[int, int] | None = None
        """The tile the current window is centred on."""
        self.compiles = 0
        """Windows compiled so far."""

    def model_for(self, xy_m: np.ndarray) -> mujoco.MjModel | None:
        """The window's model if the robot at ``xy_m`` has left the current tile, else None."""
        tile = self.tiles.tile_of(xy_m)
        if tile == self.tile:
            return None
        self.tile = tile
        self.compiles += 1
        return self._compile(self.tiles.window(tile))


def carry_state(
    old_model: mujoco.MjModel, old: mujoco.MjData, new_model: mujoco.MjModel
) -> mujoco.MjData:
    """New data for ``new_model`` in the state of ``old`` (same bodies, joints, actuators).

    Everything a step depends on is carried: MuJoCo's integration state (time, positions,
    velocities, controls, mocap poses, the solver's warm start) and which kinematic trees
    are asleep; and what the last step left that is read before the next (the bodies' poses,
    one step old as ``mj_step`` leaves them, and the sensors' readings). No ``mj_forward``:
    it would solve the constraints again and change the warm start.
    """
    what = int(mujoco.mjtState.mjSTATE_INTEGRATION)
    state = np.empty(mujoco.mj_stateSize(old_model, what))
    mujoco.mj_getState(old_model, old, state, what)
    new = mujoco.MjData(new_model)
    mujoco.mj_setState(new_model, new, state, what)
    new.tree_asleep[:] = old.tree_asleep
    for name in ("xpos", "xquat", "xmat", "xipos", "ximat", "sensordata"):
        getattr(new, name)[:] = getattr(old, name)
    return new
