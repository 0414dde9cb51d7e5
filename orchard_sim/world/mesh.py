"""Triangle mesh of the static scene for the ray caster (trimesh; embree does the casting).

The mesh is built from the same primitives as the MuJoCo model. Each primitive kind has a
unit template (an icosphere, an n-gon prism, a cube) that is scaled, rotated and moved in one
vectorised step per kind, so a 400-tree orchard meshes in well under a second. Every face
remembers the category and element of the primitive it came from, which is how a LiDAR hit
is labelled (tree, canopy, post, wire, ground, tag, obstacle).

Tessellation error against MuJoCo's analytic shapes stays well under the LiDAR's 3 cm range
noise. Templates are scaled so their faces straddle the true surface (vertices slightly
outside, face centres slightly inside) rather than lying wholly inside it: 16-sided cylinders
are then within +-1 % of the radius (0.7 mm on a 7 cm trunk), leaf clusters (icosphere, 80
faces) within +-3.4 % (1.4 cm on a 0.42 m semi-axis); finer spheres quadruple the faces and
the BVH build time for no gain a porous canopy could show. Measured against MuJoCo's own ray casts
in tests/world/test_mesh_and_terrain.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from nav_stack.geometry import quat_to_matrix
from orchard_sim.world.geometry import (
    BOX,
    CAPSULE,
    CYLINDER,
    ELLIPSOID,
    SPHERE,
    GeomCategory,
    Primitives,
    static_primitives,
)
from orchard_sim.world.layout import OrchardLayout

CYLINDER_SECTIONS = 16
WIRE_SECTIONS = 6
SPHERE_SUBDIVISIONS = 1
CAP_SUBDIVISIONS = 0


@dataclass(frozen=True, eq=False)
class StaticMesh:
    """The static scene as one triangle mesh with a label per face.

    Attributes:
        mesh: All triangles, world ENU.
        face_category: (F,) :class:`GeomCategory` of each face.
        face_element: (F,) index of the tree, post, wire ... each face belongs to.
        face_primitive: (F,) index into ``primitives`` of each face's shape (-1: ground).
        primitives: The shapes the mesh was made from.
    """

    mesh: trimesh.Trimesh
    face_category: np.ndarray
    face_element: np.ndarray
    face_primitive: np.ndarray
    primitives: Primitives


def _unit_cylinder(sections: int) -> trimesh.Trimesh:
    """Cylinder of (mean) radius 1 from z = -1 to z = 1."""
    cylinder = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=sections)
    cylinder.vertices[:, :2] *= 2.0 / (1.0 + np.cos(np.pi / sections))
    return cylinder


def _unit_sphere(subdivisions: int) -> trimesh.Trimesh:
    """Icosphere of (mean) radius 1: vertices just outside, face centres just inside."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    plane_distance = np.abs(np.einsum("ij,ij->i", sphere.face_normals, sphere.triangles[:, 0]))
    sphere.vertices *= 2.0 / (1.0 + plane_distance.min())
    return sphere


def _place(
    template: trimesh.Trimesh,
    scale: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    offset_z: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N*V, 3) and faces (N*F, 3) of N scaled, rotated, moved copies of a template."""
    v = template.vertices[None, :, :] * scale[:, None, :]
    if offset_z is not None:
        v[:, :, 2] += offset_z[:, None]
    v = np.einsum("nij,nvj->nvi", rot, v) + pos[:, None, :]
    n_v = len(template.vertices)
    faces = template.faces[None, :, :] + (n_v * np.arange(len(pos)))[:, None, None]
    return v.reshape(-1, 3), faces.reshape(-1, 3)


def _primitive_triangles(prims: Primitives) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangles of all primitives: vertices, faces, and the primitive index of each face."""
    sphere = _unit_sphere(SPHERE_SUBDIVISIONS)
    small_sphere = _unit_sphere(CAP_SUBDIVISIONS)
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    rot = quat_to_matrix(prims.quat_wxyz)
    size = prims.size
    vertices, faces, owner = [], [], []
    n_vertices = 0

    def emit(
        mask: np.ndarray,
        template: trimesh.Trimesh,
        scale: np.ndarray,
        offset_z: np.ndarray | None = None,
    ) -> None:
        nonlocal n_vertices
        idx = np.flatnonzero(mask)
        if len(idx) == 0:
            return
        v, f = _place(
            template,
            scale[idx],
            prims.pos_m[idx],
            rot[idx],
            None if offset_z is None else offset_z[idx],
        )
        vertices.append(v)
        faces.append(f + n_vertices)
        owner.append(np.repeat(idx, len(template.faces)))
        n_vertices += len(v)

    kind = prims.kind
    thin = size[:, 0] < 0.01
    r, half = size[:, 0], size[:, 1]
    emit(kind == SPHERE, sphere, np.repeat(r[:, None], 3, 1))
    emit(kind == ELLIPSOID, sphere, size)
    emit(kind == BOX, box, size)
    for mask, sections in ((~thin, CYLINDER_SECTIONS), (thin, WIRE_SECTIONS)):
        m = mask & ((kind == CYLINDER) | (kind == CAPSULE))
        emit(m, _unit_cylinder(sections), np.column_stack([r, r, half]))
    # Capsule caps: a sphere at each end of the axis.
    caps = kind == CAPSULE
    cap_scale = np.repeat(r[:, None], 3, 1)
    template = small_sphere
    emit(caps, template, cap_scale, offset_z=half / np.maximum(r, 1e-12))
    emit(caps, template, cap_scale, offset_z=-half / np.maximum(r, 1e-12))
    return np.concatenate(vertices), np.concatenate(faces), np.concatenate(owner)


def _ground_triangles(layout: OrchardLayout) -> tuple[np.ndarray, np.ndarray]:
    """The ground: two triangles for a plane, or the heightfield's grid of triangles."""
    terrain = layout.terrain
    lo = terrain.origin_xy_m
    sx, sy = terrain.size_xy_m
    if terrain.flat:
        v = np.array(
            [
                [lo[0], lo[1], 0.0],
                [lo[0] + sx, lo[1], 0.0],
                [lo[0] + sx, lo[1] + sy, 0.0],
                [lo[0], lo[1] + sy, 0.0],
            ]
        )
        return v, np.array([[0, 1, 2], [0, 2, 3]])
    n_y, n_x = terrain.heights_m.shape
    xs = lo[0] + terrain.resolution_m * np.arange(n_x)
    ys = lo[1] + terrain.resolution_m * np.arange(n_y)
    x, y = np.meshgrid(xs, ys)
    v = np.column_stack([x.ravel(), y.ravel(), terrain.heights_m.ravel()])
    i, j = np.meshgrid(np.arange(n_y - 1), np.arange(n_x - 1), indexing="ij")
    a = (i * n_x + j).ravel()
    b, c, d = a + 1, a + n_x + 1, a + n_x
    return v, np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def static_mesh(layout: OrchardLayout, prims: Primitives | None = None) -> StaticMesh:
    """Tessellate the static orchard (ground included) into one labelled triangle mesh.

    Args:
        layout: The orchard.
        prims: Its primitives, if already computed (``static_primitives(layout)``).

    Returns:
        The mesh with per-face category and element labels.
    """
    prims = static_primitives(layout) if prims is None else prims
    v, f, owner = _primitive_triangles(prims)
    gv, gf = _ground_triangles(layout)
    vertices = np.concatenate([v, gv])
    faces = np.concatenate([f, gf + len(v)])
    category = np.concatenate([prims.category[owner], np.full(len(gf), int(GeomCategory.GROUND))])
    element = np.concatenate([prims.element[owner], np.zeros(len(gf), dtype=int)])
    primitive = np.concatenate([owner, np.full(len(gf), -1)])
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    return StaticMesh(mesh, category, element, primitive, prims)
