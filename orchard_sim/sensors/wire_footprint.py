"""Thin wires in a LiDAR beam's footprint: a 5 mm wire returns wherever the beam covers it.

An infinitesimal ray meets a trellis wire only when it passes within the wire's radius of its
axis, so a ray-cast LiDAR sees wires several times less often than a real one, whose beam is
centimetres wide at a few metres (VLP-16: 12.7 x 9.5 mm at the exit, diverging 3.0 x 1.5
mrad). Here each firing is tested against the wires it passes near: Embree casts the rays
against cylinders around the wires as wide as the widest footprint (a coarse filter), then
the exact closest approach of the ray to the wire's axis says whether the wire lies inside
the elliptical footprint at that range and what share of the footprint it covers (a uniform
beam profile across it). A covered wire is checked for a line of sight by a ray aimed at it
through the real scene. Its return then competes with the firing's own return as an edge's
two surfaces do (:meth:`orchard_sim.sensors.lidar.Lidar._footprint_returns`): their powers
(share x reflectivity / range^2) merge into one range when the pulse cannot resolve them,
else the stronger wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from orchard_sim.sensors.embree_scene import MIN_RAYS_PER_THREAD, EmbreeTriangles
from orchard_sim.sensors.wire_kernel import wire_band, wire_coverage

SECTIONS = 8
"""Sides of the polygonal cylinders the coarse filter casts against."""


@dataclass(frozen=True)
class BeamShape:
    """A laser beam's cross-section: its size at the exit and its divergence (full widths)."""

    exit_width_m: float
    exit_height_m: float
    divergence_horizontal_rad: float
    divergence_vertical_rad: float

    def widest_m(self, range_m: float) -> float:
        """The larger full width of the footprint at ``range_m``."""
        return max(
            self.exit_width_m + self.divergence_horizontal_rad * range_m,
            self.exit_height_m + self.divergence_vertical_rad * range_m,
        )


@dataclass(frozen=True, eq=False)
class WireCandidates:
    """Firings whose footprint covers a wire (see :meth:`WireFootprint.covered`).

    Attributes:
        ray: (K,) index of the firing.
        wire: (K,) wire covered (the nearest along the ray the filter found).
        range_m: (K,) range along the firing to its closest approach to the wire's axis.
        aim: (K, 3) unit direction from the firing's origin to the wire's closest point.
        share: (K,) share of the footprint the wire covers, in (0, 1].
    """

    ray: np.ndarray
    wire: np.ndarray
    range_m: np.ndarray
    aim: np.ndarray
    share: np.ndarray


class WireFootprint:
    """The wires of the orchard as a footprint sees them.

    Args:
        start_xyz_m: (W, 3) start of each straight wire span.
        end_xyz_m: (W, 3) its end.
        radius_m: The wires' radius.
        beam: The beam's cross-section.
        max_range_m: Farthest range a firing is tested to: where even a whole wire's
            share of the footprint returns too little power to be detected
            (:func:`detectable_range_m`).
        threads: Threads the coarse filter traces on (None: the default).
    """

    def __init__(
        self,
        start_xyz_m: np.ndarray,
        end_xyz_m: np.ndarray,
        radius_m: float,
        beam: BeamShape,
        max_range_m: float,
        threads: int | None = None,
    ) -> None:
        self.start = np.asarray(start_xyz_m, dtype=float)
        span = np.asarray(end_xyz_m, dtype=float) - self.start
        self.length_m = np.linalg.norm(span, axis=1)
        self.axis = span / np.maximum(self.length_m, 1e-12)[:, None]
        self.radius_m = radius_m
        self.beam = beam
        self.max_range_m = max_range_m
        # Polygonal cylinders circumscribing the widest footprint around each wire.
        reach = (radius_m + 0.5 * beam.widest_m(max_range_m)) / np.cos(np.pi / SECTIONS)
        ends_z = np.concatenate([self.start[:, 2], np.asarray(end_xyz_m, dtype=float)[:, 2]])
        self._z_band = (ends_z.min() - reach, ends_z.max() + reach) if len(ends_z) else (0, 0)
        tubes = _tubes(self.start, np.asarray(end_xyz_m, dtype=float), reach)
        self.n_wires = len(self.start)
        self._wire_of_face = np.repeat(np.arange(self.n_wires), tubes.shape[1])
        self._embree = EmbreeTriangles(tubes.reshape(-1, 3, 3), threads=threads)

    def covered(
        self, origins_m: np.ndarray, directions: np.ndarray, limit_m: np.ndarray
    ) -> WireCandidates:
        """The firings whose footprint covers a wire nearer than ``limit_m`` (their returns).

        Args:
            origins_m: (N, 3) firing origins, world.
            directions: (N, 3) unit directions.
            limit_m: (N,) range of each firing's own return (inf for none).
        """
        none = np.zeros(0, dtype=int)
        if self.n_wires == 0:
            return WireCandidates(none, none, np.zeros(0), np.zeros((0, 3)), np.zeros(0))
        limit_m = np.asarray(limit_m, dtype=float)
        ray, wire, t, aim, share = self._embree.blocks.concatenated(
            lambda a, b: self._covered_block(a, b, origins_m, directions, limit_m),
            len(origins_m),
            MIN_RAYS_PER_THREAD,
        )
        return WireCandidates(ray, wire, t, aim, share)

    def _covered_block(
        self,
        first: int,
        stop: int,
        origins_m: np.ndarray,
        directions: np.ndarray,
        limit_m: np.ndarray,
    ) -> tuple[np.ndarray, ...]:
        """:meth:`covered`'s candidates among the firings ``first`` to ``stop - 1``, in order.

        Each firing's test is its own, so the blocks of a scan, joined in order, are what one
        block over the scan finds.
        """
        # Only firings whose heights over the tested range meet the wires' band go on.
        near, origins, dirs, reach = wire_band(
            origins_m[first:stop],
            directions[first:stop],
            limit_m[first:stop],
            self.max_range_m,
            *self._z_band,
        )
        _, face = self._embree.trace(origins, dirs, reach)
        found = face >= 0
        ray = near[found] + first
        wire = self._wire_of_face[face[found]]
        beam = self.beam
        # Closest approach to the span, and the share of the elliptical footprint across the
        # wire: its components along the beam's horizontal axis (d x z, normalised) and, the
        # rest of it off the beam's direction, its vertical one (:mod:`.wire_kernel`).
        keep, t, share, aim = wire_coverage(
            ray,
            wire,
            origins_m,
            directions,
            self.start,
            self.axis,
            self.length_m,
            self.radius_m,
            beam.exit_width_m,
            beam.exit_height_m,
            beam.divergence_horizontal_rad,
            beam.divergence_vertical_rad,
            limit_m,
            self.max_range_m,
        )
        return ray[keep], wire[keep], t[keep], aim[keep], share[keep]

    def close(self) -> None:
        """Stop the coarse filter's threads."""
        self._embree.close()


def _tubes(start_m: np.ndarray, end_m: np.ndarray, radius_m: float) -> np.ndarray:
    """(W, F, 3, 3) triangles of a closed polygonal cylinder of ``radius_m`` around each span.

    One cylinder of unit height along z (trimesh's, :data:`SECTIONS` sides) stretched to each
    span's length, turned onto its axis (the shortest rotation taking z to it) and moved to
    its middle: all spans at once.
    """
    unit = trimesh.creation.cylinder(radius_m, height=1.0, sections=SECTIONS)
    triangles = unit.vertices[unit.faces]  # (F, 3, 3), z in [-0.5, 0.5]
    span = end_m - start_m
    length = np.linalg.norm(span, axis=1)
    axis = span / np.maximum(length, 1e-12)[:, None]
    # Rodrigues' rotation from z to each axis: I + [v]x + [v]x^2 / (1 + c), v = z x u, c = z.u
    # (a span pointing straight down is turned the other way up: the same cylinder).
    axis = np.where(axis[:, 2:3] < -0.999999, -axis, axis)
    v = np.stack([-axis[:, 1], axis[:, 0], np.zeros(len(axis))], axis=1)
    c = axis[:, 2]
    vx = np.zeros((len(axis), 3, 3))
    vx[:, 0, 1], vx[:, 0, 2] = -v[:, 2], v[:, 1]
    vx[:, 1, 0], vx[:, 1, 2] = v[:, 2], -v[:, 0]
    vx[:, 2, 0], vx[:, 2, 1] = -v[:, 1], v[:, 0]
    rotation = np.eye(3) + vx + (vx @ vx) / (1.0 + c)[:, None, None]
    stretched = (
        triangles[None] * np.stack([np.ones_like(length)] * 2 + [length], 1)[:, None, None, :]
    )
    middle = 0.5 * (start_m + end_m)
    return np.einsum("wij,wfkj->wfki", rotation, stretched) + middle[:, None, None, :]


def detectable_range_m(
    beam: BeamShape, radius_m: float, power_ratio_at_1m: float, floor: float = 1.0
) -> float:
    """Range beyond which a wire's return is too weak to test for.

    A wire covering ``2 r / w(range)`` of the footprint (the narrower of its width and height)
    returns ``power_ratio_at_1m * share / range^2`` of the detection threshold; past the range
    where that falls below ``floor`` (6 dB under the threshold: detected about 2 % of the
    time) it is not looked for.
    """
    ranges = np.geomspace(0.1, 1000.0, 2000)
    narrow = np.minimum(
        beam.exit_width_m + beam.divergence_horizontal_rad * ranges,
        beam.exit_height_m + beam.divergence_vertical_rad * ranges,
    )
    share = np.minimum(1.0, 2.0 * radius_m / np.maximum(narrow, 1e-12))
    ratio = power_ratio_at_1m * share / ranges**2
    return float(ranges[np.flatnonzero(ratio >= floor)].max(initial=0.1))
