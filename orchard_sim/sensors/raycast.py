"""Ray casting against the static orchard with Embree, with porous leaves.

``mj_multiRay`` tests every world-body geom for every ray (about 0.8 s per 28,800-ray scan
in a 400-tree orchard); Embree's BVH over the triangle mesh of the same scene does it in
about 10 ms, nearly independent of orchard size. The BVH is built once, when the caster is
made (0.3-4 s for 100-1600 trees), never lazily at the first scan.

Leaves are porous: a ray that enters a leaf cluster passes through it with probability
``porosity`` and goes on from where it leaves the cluster (the exit of the analytic ellipsoid,
so a cluster costs one more cast, not two); leaving a cluster never stops a ray. By default
the pass is drawn afresh for every ray; with ``canopy_cell_m`` it is a property of the spot
where the ray enters the cluster (a hash of that cell of space and the cluster), so the gaps
in the leaves stay where they are from one sweep to the next, as a real canopy's do, moving
only as the clusters sway in the wind (``canopy_shift_m``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from nav_stack.geometry import quat_to_matrix, unit_quat
from orchard_sim.sensors.blocks import BlockRunner
from orchard_sim.sensors.embree_scene import MIN_RAYS_PER_THREAD, EmbreeTriangles
from orchard_sim.sensors.raycast_kernel import (
    PASS_COHERENT,
    PASS_DRAWN,
    PASS_NONE,
    coherent_pass,
    leaf_step,
    restart_rays,
    take_hits,
)
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.mesh import StaticMesh
from orchard_sim.world.obstacles import ObstacleCourse

__all__ = ["RayHits", "SceneRaycaster", "coherent_pass"]

MAX_LEAF_LAYERS = 8
"""After this many leaf clusters a ray is taken as stopped by leaves."""

RESTART_OFFSET_M = 1e-3
"""A ray going on past a leaf restarts this far beyond the hit."""

_NO_SHIFT = np.zeros((0, 3))


@dataclass(frozen=True, eq=False)
class RayHits:
    """Result of casting N rays.

    Attributes:
        distance_m: (N,) distance to the hit, inf where nothing was hit within range.
        face: (N,) triangle hit, -1 for none.
        leaf_layers: (N,) leaf clusters the ray entered (and passed or stopped in).
        face_category: Category of every triangle of the scene.
        face_element: Element of every triangle of the scene.
        power_share: (N,) share of the beam's power the returning surface reflects, where a
            footprint model split the beam (None: the whole beam, every ray).
    """

    distance_m: np.ndarray
    face: np.ndarray
    leaf_layers: np.ndarray
    face_category: np.ndarray
    face_element: np.ndarray
    power_share: np.ndarray | None = None

    @property
    def hit(self) -> np.ndarray:
        """True where something was hit."""
        return self.face >= 0

    def labels(self, rays: np.ndarray | slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """:class:`GeomCategory` and element hit by the selected rays (-1 for none).

        Looked up on demand: gathering labels from a scene of a million triangles costs
        about a millisecond per 28,800 rays, so callers select the rays they keep first.
        """
        face = self.face[rays]
        found = face >= 0
        category = np.full(len(face), -1, dtype=np.int16)
        element = np.full(len(face), -1, dtype=np.int32)
        category[found] = self.face_category[face[found]]
        element[found] = self.face_element[face[found]]
        return category, element

    @property
    def category(self) -> np.ndarray:
        """:class:`GeomCategory` hit by each ray, -1 for none."""
        return self.labels()[0]

    @property
    def element(self) -> np.ndarray:
        """Element hit by each ray, -1 for none."""
        return self.labels()[1]


NORMALS_CHUNK = 1 << 20
"""Faces whose normals are computed at a time (a multiple of any SIMD block)."""


def face_normals_f32(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Trimesh's face normals (zero for a degenerate face) as float32, the same to the bit.

    A million faces at a time: ``Trimesh.face_normals`` keeps the (F, 3, 3) float64 triangles
    and their cross products besides the normals (1.9 GB more for a 20 ha block's 17 million
    faces, 8 s).
    """
    out = np.empty((len(faces), 3), np.float32)
    for start in range(0, len(faces), NORMALS_CHUNK):
        part = faces[start : start + NORMALS_CHUNK]
        unit, valid = trimesh.triangles.normals(vertices[part])
        normals = np.zeros((len(part), 3))
        normals[valid] = unit
        out[start : start + len(part)] = normals
    return out


class SceneRaycaster:
    """Casts rays against a :class:`StaticMesh` (the robot is not in it: it never sees itself).

    Moving obstacles are not in the BVH: with ``moving`` given, a cast that says when each ray
    is cast (``ray_time_s``) also meets them where they are at that time (analytically,
    :meth:`ObstacleCourse.cast`), nearest hit wins. Such a hit is reported as face
    ``n_static_faces + ray`` (one slot per ray after the static faces, labelled and given its
    normal by the cast that made it): read a :class:`RayHits`' labels before the next cast.

    Args:
        scene: The labelled triangle mesh of the orchard.
        moving: Today's moving obstacles, or None.
        max_rays: The most rays one cast with ``ray_time_s`` holds (slots for moving hits).
        threads: Threads Embree traces on (None:
            :func:`orchard_sim.sensors.embree_scene.run_threads`).
    """

    def __init__(
        self,
        scene: StaticMesh,
        moving: ObstacleCourse | None = None,
        max_rays: int = 65536,
        threads: int | None = None,
    ) -> None:
        self._embree = EmbreeTriangles(scene.mesh.vertices, scene.mesh.faces, threads)
        self.face_category = scene.face_category.astype(np.int16)
        self.face_element = scene.face_element.astype(np.int32)
        self.face_normal = face_normals_f32(scene.mesh.vertices, scene.mesh.faces)
        self._is_leaf = self.face_category == GeomCategory.CANOPY
        # Leaf clusters as ellipsoids, by face: centre, rotation, semi-axes.
        self.face_primitive = scene.face_primitive.astype(np.int32)
        prims = scene.primitives
        self._ellipsoid_centre = prims.pos_m
        self._ellipsoid_rotation = quat_to_matrix(unit_quat(prims.quat_wxyz))
        self._ellipsoid_radii = np.maximum(prims.size, 1e-9)
        self.n_clusters = len(prims.pos_m)
        """Number of leaf clusters (primitives), the range of ``face_primitive``."""
        canopy = prims.category == GeomCategory.CANOPY
        self._canopy_ids = np.flatnonzero(canopy)
        self._canopy_x, self._canopy_y = prims.pos_m[canopy, 0], prims.pos_m[canopy, 1]
        self._canopy_reach_m = float(np.max(self._ellipsoid_radii[canopy], initial=0.0))
        self.n_static_faces = len(self.face_category)
        self.moving = moving if moving is not None and len(moving) else None
        if self.moving is not None:
            slots = max_rays
            self.face_category = np.concatenate(
                [self.face_category, np.full(slots, GeomCategory.OBSTACLE, np.int16)]
            )
            self.face_element = np.concatenate([self.face_element, np.zeros(slots, np.int32)])
            self.face_normal = np.concatenate([self.face_normal, np.zeros((slots, 3), np.float32)])
            self._is_leaf = np.concatenate([self._is_leaf, np.zeros(slots, bool)])
            self.face_primitive = np.concatenate([self.face_primitive, np.zeros(slots, np.int32)])
            self._mover_element = np.array([m.element for m in self.moving.movers], np.int32)

    def clusters_within_reach(self, origins_m: np.ndarray, max_range_m: float) -> np.ndarray:
        """Indices of the leaf clusters a ray from ``origins_m`` (N, 3) can enter.

        Those whose centre is within ``max_range_m`` (plus the cluster's size) of the
        origins' bounding box: a ray goes no farther, through however many clusters.
        """
        lo, hi = origins_m[:, :2].min(axis=0), origins_m[:, :2].max(axis=0)
        centre = 0.5 * (lo + hi)
        reach = max_range_m + 0.5 * float(np.hypot(*(hi - lo))) + self._canopy_reach_m
        dx, dy = self._canopy_x - centre[0], self._canopy_y - centre[1]
        return self._canopy_ids[dx * dx + dy * dy <= reach * reach]

    def _first_hits(
        self, origins: np.ndarray, directions: np.ndarray, max_range_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        return self._embree.first_hits(origins, directions, max_range_m)

    @property
    def threads(self) -> int:
        """Threads a large cast is spread over (the results do not depend on it)."""
        return self._embree.threads

    @property
    def blocks(self) -> BlockRunner:
        """The caster's threads, for per-ray work over a cast's rays (:mod:`.blocks`)."""
        return self._embree.blocks

    def close(self) -> None:
        """Stop the caster's threads (casting afterwards starts them again)."""
        self._embree.close()

    def cast(
        self,
        origins_m: np.ndarray,
        directions: np.ndarray,
        max_range_m: float | np.ndarray,
        porosity: float = 0.0,
        rng: np.random.Generator | None = None,
        canopy_cell_m: float | None = None,
        canopy_shift_m: np.ndarray | None = None,
        ray_time_s: np.ndarray | None = None,
    ) -> RayHits:
        """Cast rays from ``origins_m`` (N, 3) along unit ``directions`` (N, 3).

        Args:
            origins_m: Ray origins, world ENU.
            directions: Unit directions.
            max_range_m: Nothing beyond this is hit: one range, or (N,) one for each ray
                (not with ``ray_time_s``).
            porosity: Probability of passing through each leaf cluster entered.
            rng: Needed when ``porosity`` > 0 and the canopy is not coherent.
            canopy_cell_m: When given, whether a ray passes a cluster is fixed per cell of
                this size where it enters (:func:`coherent_pass`) instead of drawn.
            canopy_shift_m: With ``canopy_cell_m``: how far each cluster has moved (wind), so
                its gaps move with it; (K, 3) metres, one row per cluster (``n_clusters``).
            ray_time_s: (N,) when each ray is cast: moving obstacles are met where they are
                then. None: the static orchard only.

        Returns:
            The first solid hit, or the leaf that stopped the ray.
        """
        origins = np.ascontiguousarray(origins_m, dtype=np.float32)
        dirs = np.ascontiguousarray(directions, dtype=np.float32)
        n = len(origins)
        limit_m = np.broadcast_to(np.asarray(max_range_m, dtype=float), (n,))
        if porosity > 0.0 and canopy_cell_m is not None:
            mode, cell_m = PASS_COHERENT, float(canopy_cell_m)
        elif porosity > 0.0:
            assert rng is not None, "porous casting needs a random generator"
            mode, cell_m = PASS_DRAWN, 1.0
        else:
            mode, cell_m = PASS_NONE, 1.0
        shift = _NO_SHIFT if canopy_shift_m is None else np.asarray(canopy_shift_m, dtype=float)
        if mode == PASS_DRAWN:
            # The draws are made pass by pass over every ray still in the leaves, in order:
            # one cast, its passes traced on every thread.
            distance, face, layers = self._cast_rays(
                origins, dirs, limit_m, mode, porosity, rng, cell_m, shift, self._first_hits
            )
        else:
            # No draws: each ray's passes are its own, so each thread takes a block of rays
            # through all of theirs (no wait for the other block between passes).
            distance, face, layers = self.blocks.concatenated(
                lambda a, b: self._cast_rays(
                    origins[a:b],
                    dirs[a:b],
                    limit_m[a:b],
                    mode,
                    porosity,
                    None,
                    cell_m,
                    shift,
                    self._embree.trace,
                ),
                n,
                MIN_RAYS_PER_THREAD,
            )
        if self.moving is not None and ray_time_s is not None:
            assert np.ndim(max_range_m) == 0, "moving obstacles are met within one range"
            self._meet_moving(origins, dirs, ray_time_s, float(max_range_m), distance, face)
        return RayHits(distance, face, layers, self.face_category, self.face_element)

    def _cast_rays(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        limit_m: np.ndarray,
        mode: int,
        porosity: float,
        rng: np.random.Generator | None,
        cell_m: float,
        shift: np.ndarray,
        trace: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance, face and leaf layers of rays cast through the porous canopy by ``trace``."""
        n = len(origins)
        t, face = trace(origins, dirs, limit_m.astype(np.float32))
        distance = np.where(face >= 0, t.astype(float), np.inf)
        layers = np.zeros(n, dtype=np.int16)
        # Only rays that met leaves go on; everything else is final after one pass.
        active = np.flatnonzero(face >= 0)
        active = active[self._is_leaf[face[active]]]
        travelled = np.zeros(n)
        no_draws = np.zeros(0)
        for _ in range(MAX_LEAF_LAYERS + 1):
            if len(active) == 0:
                break
            go_on, through = leaf_step(
                active,
                origins,
                dirs,
                distance,
                face,
                layers,
                self.face_normal,
                self.face_primitive,
                mode,
                float(porosity),
                rng.random(len(active)) if rng is not None and mode == PASS_DRAWN else no_draws,
                cell_m,
                shift,
                MAX_LEAF_LAYERS,
            )
            if len(go_on) == 0:
                break
            # Restart beyond the cluster (entering rays) or just beyond the leaf (leaving rays);
            # the hit is undone until something further is found.
            start, towards, remaining = restart_rays(
                go_on,
                through,
                origins,
                dirs,
                distance,
                face,
                travelled,
                limit_m,
                self.face_primitive,
                self._ellipsoid_centre,
                self._ellipsoid_rotation,
                self._ellipsoid_radii,
                RESTART_OFFSET_M,
            )
            t_next, face_next = trace(start, towards, remaining)
            active = take_hits(go_on, t_next, face_next, travelled, distance, face, self._is_leaf)
        return distance, face, layers

    def _meet_moving(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        ray_time_s: np.ndarray,
        max_range_m: float,
        distance: np.ndarray,
        face: np.ndarray,
    ) -> None:
        """Where a moving obstacle is nearer than the static hit, it is the hit (in place)."""
        assert self.moving is not None
        n = len(origins)
        if n > len(self.face_category) - self.n_static_faces:
            raise ValueError(f"{n} rays in one cast: the caster has slots for fewer")
        d_moving, which, normal = self.moving.cast(origins, dirs, ray_time_s, max_range_m)
        nearer = np.flatnonzero(d_moving < distance)
        if len(nearer) == 0:
            return
        slot = self.n_static_faces + nearer
        distance[nearer] = d_moving[nearer]
        face[nearer] = slot
        self.face_normal[slot] = normal[nearer]
        self.face_element[slot] = self._mover_element[which[nearer]]
