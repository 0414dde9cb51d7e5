"""The static scene as a list of primitive shapes, shared by MuJoCo and the ray caster.

:func:`static_primitives` turns a layout into spheres, capsules, ellipsoids, cylinders and
boxes in MuJoCo's size convention. :func:`orchard_sim.world.build.build_model` adds each as a
geom to the world body; :func:`orchard_sim.world.mesh.static_mesh` tessellates the same list,
so the physics, the renderer and the LiDAR see one scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import mujoco
import numpy as np
import numpy.typing as npt

from orchard_sim.world.layout import OrchardLayout


class GeomCategory(IntEnum):
    """What a geom (or a ray hit) is. Used for scoring and by sensors, never by the nav stack."""

    GROUND = 0
    ROBOT = 1
    TREE = 2
    CANOPY = 3
    POST = 4
    WIRE = 5
    TAG = 6
    OBSTACLE = 7


MUJOCO_GROUP: dict[GeomCategory, int] = {
    GeomCategory.GROUND: 0,
    GeomCategory.ROBOT: 1,
    GeomCategory.TREE: 2,
    GeomCategory.CANOPY: 3,
    GeomCategory.POST: 4,
    GeomCategory.WIRE: 4,
    GeomCategory.TAG: 5,
    GeomCategory.OBSTACLE: 5,
}
"""MuJoCo geom group of each category. MuJoCo has six groups (0-5) for eight categories, so
trellis posts share group 4 with wires and tags share group 5 with obstacles; the exact
category of every geom is in :func:`orchard_sim.world.build.geom_categories`."""

SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
ELLIPSOID = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)
CYLINDER = int(mujoco.mjtGeom.mjGEOM_CYLINDER)
BOX = int(mujoco.mjtGeom.mjGEOM_BOX)


@dataclass(frozen=True, eq=False)
class Primitives:
    """Primitive shapes as parallel arrays (one row per shape).

    Attributes:
        kind: MuJoCo geom type (``mjtGeom``) of each shape.
        size: (N, 3) MuJoCo size: sphere (r), capsule/cylinder (r, half-length), ellipsoid and
            box (semi-axes / half-extents). Unused entries are 0.
        pos_m: (N, 3) centre in world ENU.
        quat_wxyz: (N, 4) orientation; the local z axis is the capsule/cylinder axis.
        category: (N,) :class:`GeomCategory`.
        element: (N,) index of the tree, post, wire, tag, obstacle ... within its category.
    """

    kind: np.ndarray
    size: np.ndarray
    pos_m: np.ndarray
    quat_wxyz: np.ndarray
    category: np.ndarray
    element: np.ndarray

    def __len__(self) -> int:
        return len(self.kind)


def quat_z_to(direction: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) rotating +z onto each (N, 3) unit direction."""
    d = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    # q = (1 + z·d, z × d) normalised; z × d = (-d_y, d_x, 0).
    q = np.column_stack([1.0 + d[:, 2], -d[:, 1], d[:, 0], np.zeros(len(d))])
    norm = np.linalg.norm(q, axis=1)
    flipped = norm < 1e-9  # d = -z: rotate half a turn about x.
    q[flipped] = [0.0, 1.0, 0.0, 0.0]
    norm[flipped] = 1.0
    return q / norm[:, None]


def quat_yaw(yaw_rad: npt.ArrayLike) -> np.ndarray:
    """Quaternions (w, x, y, z) of rotations about +z."""
    half = 0.5 * np.asarray(yaw_rad, dtype=float)
    return np.column_stack([np.cos(half), np.zeros_like(half), np.zeros_like(half), np.sin(half)])


class _Builder:
    """Collects primitives group by group, then stacks them."""

    def __init__(self) -> None:
        self._parts: list[tuple[np.ndarray, ...]] = []

    def add(
        self,
        kind: int,
        size: npt.ArrayLike,
        pos: npt.ArrayLike,
        quat: npt.ArrayLike,
        category: GeomCategory,
        element: npt.ArrayLike,
    ) -> None:
        pos = np.asarray(pos, dtype=float).reshape(-1, 3)
        n = len(pos)
        if n == 0:
            return
        full_size = np.zeros((n, 3))
        size = np.asarray(size, dtype=float).reshape(n, -1)
        full_size[:, : size.shape[1]] = size
        self._parts.append(
            (
                np.full(n, kind),
                full_size,
                np.asarray(pos, dtype=float),
                np.asarray(quat, dtype=float),
                np.full(n, int(category)),
                np.asarray(element),
            )
        )

    def add_segments(
        self,
        kind: int,
        radius: npt.ArrayLike,
        start: np.ndarray,
        end: np.ndarray,
        category: GeomCategory,
        element: np.ndarray,
    ) -> None:
        """Capsules or cylinders from ``start`` to ``end``."""
        axis = end - start
        half = 0.5 * np.linalg.norm(axis, axis=1)
        radius = np.broadcast_to(radius, half.shape)
        self.add(
            kind,
            np.column_stack([radius, half]),
            0.5 * (start + end),
            quat_z_to(axis),
            category,
            element,
        )

    def build(self) -> Primitives:
        columns = list(zip(*self._parts, strict=True))
        return Primitives(*(np.concatenate(c) for c in columns))


def tree_segments(layout: OrchardLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Trunk and leader segments of every tree.

    Returns:
        start (M, 3), end (M, 3), radius (M,), tree index (M,): for each tree the trunk from
        just below the ground to the fork, then its left and right leaders to the tip.
    """
    cfg = layout.config
    base = layout.tree_base_xyz_m
    heading = layout.tree_row_heading_rad
    n = len(base)
    left = np.column_stack([-np.sin(heading), np.cos(heading), np.zeros(n)])
    fork = base + np.array([0.0, 0.0, cfg.tree.trunk_height_m])
    starts, ends, radii, trees = (
        [base - np.array([0.0, 0.0, 0.1])],
        [fork],
        [np.full(n, cfg.tree.trunk_radius_m)],
        [np.arange(n)],
    )
    for side, sign in enumerate((1.0, -1.0)):
        angle = layout.planted.tree_leader_angle_rad[:, side]
        length = (layout.planted.tree_height_m - cfg.tree.trunk_height_m) / np.cos(angle)
        direction = sign * np.sin(angle)[:, None] * left + np.cos(angle)[:, None] * np.array(
            [0.0, 0.0, 1.0]
        )
        starts.append(fork)
        ends.append(fork + length[:, None] * direction)
        radii.append(np.full(n, cfg.tree.leader_radius_m))
        trees.append(np.arange(n))
    return (
        np.concatenate(starts),
        np.concatenate(ends),
        np.concatenate(radii),
        np.concatenate(trees),
    )


def static_primitives(layout: OrchardLayout) -> Primitives:
    """Every static shape of the orchard except the ground.

    Args:
        layout: The orchard.

    Returns:
        Trunks and leaders (capsules), leaf clusters (ellipsoids), posts (cylinders), trellis
        arms (capsules), wires (cylinders), tag brackets (boxes), tags (thin boxes) and
        obstacles.
    """
    cfg = layout.config
    b = _Builder()

    start, end, radius, tree = tree_segments(layout)
    b.add_segments(CAPSULE, radius, start, end, GeomCategory.TREE, tree)

    canopy = layout.canopy
    b.add(
        ELLIPSOID,
        canopy.radii_m,
        canopy.centre_xyz_m,
        quat_yaw(canopy.yaw_rad),
        GeomCategory.CANOPY,
        canopy.tree,
    )

    trellis = cfg.trellis
    post_base = layout.post_base_xyz_m
    n_posts = len(post_base)
    post_ids = np.arange(n_posts)
    fork = post_base + np.array([0.0, 0.0, trellis.fork_height_m])
    b.add_segments(
        CYLINDER,
        trellis.post_radius_m,
        post_base - np.array([0.0, 0.0, 0.3]),
        fork,
        GeomCategory.POST,
        post_ids,
    )
    heading = layout.post_row_heading_rad
    left = np.column_stack([-np.sin(heading), np.cos(heading), np.zeros(n_posts)])
    y_angle = np.radians(trellis.y_angle_deg)
    arm_length = (trellis.top_height_m - trellis.fork_height_m) / np.cos(y_angle)
    for sign in (1.0, -1.0):
        direction = sign * np.sin(y_angle) * left + np.array([0.0, 0.0, np.cos(y_angle)])
        b.add_segments(
            CAPSULE,
            0.7 * trellis.post_radius_m,
            fork,
            fork + arm_length * direction,
            GeomCategory.POST,
            post_ids,
        )

    wires = layout.wires
    b.add_segments(
        CYLINDER,
        trellis.wire_radius_m,
        wires.start_xyz_m,
        wires.end_xyz_m,
        GeomCategory.WIRE,
        np.arange(len(wires.row)),
    )

    tags = layout.tags
    n_brackets = len(layout.bracket_base_xyz_m)
    if n_brackets:
        top = cfg.tags.height_m + 0.6 * tags.size_m + 0.1
        bracket_pos = layout.bracket_base_xyz_m + np.array([0.0, 0.0, 0.5 * top - 0.15])
        b.add(
            BOX,
            np.column_stack(
                [
                    np.full(n_brackets, 0.02),
                    np.full(n_brackets, 0.02),
                    np.full(n_brackets, 0.5 * top + 0.15),
                ]
            ),
            bracket_pos,
            quat_yaw(layout.bracket_row_heading_rad),
            GeomCategory.POST,
            n_posts + np.arange(n_brackets),
        )
        # Tag plates: the black square plus its white border (tag36h11: 8 of 10 cells black).
        half_plate = 0.5 * tags.size_m * 10.0 / 8.0
        n_tags = len(tags.tag_id)
        yaw = np.arctan2(tags.normal_xy[:, 1], tags.normal_xy[:, 0])
        b.add(
            BOX,
            np.column_stack(
                [np.full(n_tags, 0.004), np.full(n_tags, half_plate), np.full(n_tags, half_plate)]
            ),
            tags.centre_xyz_m,
            quat_yaw(yaw),
            GeomCategory.TAG,
            tags.tag_id,
        )

        occlusion = cfg.tags.occlusion_fraction
        if occlusion > 0.0:
            # Leaves hanging in front of each tag, hiding that fraction of the plate from the
            # top edge down.
            normal = np.column_stack([tags.normal_xy, np.zeros(n_tags)])
            centre = tags.centre_xyz_m + 0.03 * normal
            centre[:, 2] += half_plate * (1.0 - occlusion)
            b.add(
                BOX,
                np.column_stack(
                    [
                        np.full(n_tags, 0.002),
                        np.full(n_tags, 1.1 * half_plate),
                        np.full(n_tags, occlusion * half_plate),
                    ]
                ),
                centre,
                quat_yaw(yaw),
                GeomCategory.CANOPY,
                np.full(n_tags, -1),
            )

    for i, obstacle in enumerate(layout.obstacles):
        if obstacle.shape == "box":
            b.add(
                BOX,
                [0.5 * obstacle.size_m],
                [obstacle.centre_xyz_m],
                quat_yaw([obstacle.yaw_rad]),
                GeomCategory.OBSTACLE,
                [i],
            )
        else:
            b.add(
                CYLINDER,
                [[0.5 * obstacle.size_m[0], 0.5 * obstacle.size_m[2]]],
                [obstacle.centre_xyz_m],
                quat_yaw([0.0]),
                GeomCategory.OBSTACLE,
                [i],
            )
    return b.build()
