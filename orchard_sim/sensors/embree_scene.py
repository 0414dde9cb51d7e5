"""A triangle scene in Embree, traced on several threads.

embreex traces a batch of rays without holding the GIL, so a large batch cut into one block
per thread (:class:`~orchard_sim.sensors.blocks.BlockRunner`) runs on every core. Each ray's
hit is Embree's whatever the cut, so the result is the same, to the bit, on any number of
threads.
"""

from __future__ import annotations

import os

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from orchard_sim.config import ScenarioError
from orchard_sim.sensors.blocks import BlockRunner

THREADS_ENV = "ORCHARD_SIM_THREADS"
"""Environment variable that sets :func:`run_threads` (a sweep's local workers set it)."""

MIN_RAYS_PER_THREAD = 1024
"""A batch is spread over threads only in blocks of at least this many rays (smaller ones
cost more to hand over than to trace; measured on the LiDAR's later canopy passes)."""


def run_threads() -> int:
    """Threads a scene traces on by default: the cores this process may run on, at most 2.

    :data:`THREADS_ENV` overrides it (a sweep's local workers share the cores: on two cores,
    two workers trace on one thread each).

    Raises:
        ScenarioError: The variable is set to anything but a whole number >= 1.
    """
    configured = os.environ.get(THREADS_ENV)
    if configured:
        if not configured.strip().isdigit() or int(configured) < 1:
            raise ScenarioError(f"{THREADS_ENV} = {configured[:40]!r}: must be a whole number >= 1")
        return int(configured)
    return max(1, min(2, len(os.sched_getaffinity(0))))


class EmbreeTriangles:
    """Triangles in an Embree BVH (built here, not at the first query).

    Args:
        vertices: (F, 3, 3) vertices of each triangle; or with ``faces``, (V, 3) vertices.
        faces: (F, 3) vertex indices of each triangle, or None.
        threads: Threads a batch is traced on (None: :func:`run_threads`).

    An indexed mesh is handed to Embree as one (embreex fills Embree's buffers element by
    element: 6.2 million triangles took 7.9 s as (F, 3, 3), 5.3 s indexed); the hits are the
    same to the bit (the triangles' float32 vertices are the same).
    """

    def __init__(
        self, vertices: np.ndarray, faces: np.ndarray | None = None, threads: int | None = None
    ) -> None:
        self.blocks = BlockRunner(threads if threads is not None else run_threads())
        """The threads a large batch is spread over (the results do not depend on them)."""
        self._scene = rtcore_scene.EmbreeScene()
        self._empty = len(vertices if faces is None else faces) == 0
        if self._empty:
            return
        if faces is None:
            TriangleMesh(self._scene, np.ascontiguousarray(vertices, dtype=np.float32))
        else:
            TriangleMesh(
                self._scene,
                np.ascontiguousarray(vertices, dtype=np.float32),
                np.ascontiguousarray(faces, dtype=np.int32),
            )
        self._scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32))

    def _run(
        self, origins: np.ndarray, directions: np.ndarray, max_range_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        # embreex writes the hits' distances into the array of ranges it is given: a copy,
        # so the caller's ranges stay what they were.
        ranges = np.array(max_range_m, dtype=np.float32)
        result = self._scene.run(origins, directions, dists=ranges, output=1)
        return result["tfar"], result["primID"]

    def first_hits(
        self, origins: np.ndarray, directions: np.ndarray, max_range_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit of each ray: distance and triangle (-1 for none).

        Args:
            origins: (N, 3) float32 ray origins (C-contiguous).
            directions: (N, 3) float32 unit directions.
            max_range_m: (N,) float32: nothing farther is hit.
        """
        t, face = self.blocks.concatenated(
            lambda a, b: self.trace(origins[a:b], directions[a:b], max_range_m[a:b]),
            len(origins),
            MIN_RAYS_PER_THREAD,
        )
        return t, face

    def trace(
        self, origins: np.ndarray, directions: np.ndarray, max_range_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`first_hits` on the calling thread (for work already cut into blocks)."""
        if self._empty:
            return np.asarray(max_range_m, dtype=np.float32).copy(), np.full(
                len(origins), -1, np.int32
            )
        return self._run(origins, directions, max_range_m)

    @property
    def threads(self) -> int:
        """Threads a large batch is spread over (the results do not depend on it)."""
        return self.blocks.threads

    def close(self) -> None:
        """Stop the threads (tracing afterwards starts them again)."""
        self.blocks.close()
