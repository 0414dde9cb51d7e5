"""A spinning multi-beam LiDAR, ray-cast against the orchard with motion distortion.

The channel pattern is data (:data:`PRESETS`): the elevation of each laser in firing order
and the time between two lasers' firings. One revolution has ``columns`` firings of all
lasers; a point's time is ``column * column_period + laser * firing_interval``. The sensor
pose is interpolated from the robot's recorded poses at the middle of each group of columns,
so a moving robot produces the distorted sweep a real one does.

Under field realism (``realism.lidar``) each laser's true elevation and range zero differ
from the calibration its driver uses (the points are computed with the nominal ones), the
range noise grows with range, a return must carry enough power (reflectivity times the
cosine of the incidence over the range squared, against a 10 % target at the rated range),
which also gives each point's intensity, and the canopy is spatially coherent.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nav_stack.messages import Extrinsics, LidarScan
from orchard_sim.config import CanopyConfig, LidarConfig, LidarErrorSourceConfig
from orchard_sim.seeding import robot_rng
from orchard_sim.sensors.base import SensorBase, SensorContext
from orchard_sim.sensors.lidar_kernel import (
    field_returns_block,
    footprint_edges_block,
    footprint_mix,
    grass_ranges,
    kept_returns,
    rays_on,
)
from orchard_sim.sensors.noise import GaussianNoise
from orchard_sim.sensors.raycast import RayHits, SceneRaycaster
from orchard_sim.sensors.wire_footprint import BeamShape, WireFootprint, detectable_range_m
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.wind import CanopySway

REFLECTIVITY_905NM: dict[int, float] = {
    GeomCategory.GROUND: 0.25,  # dry soil and short grass
    GeomCategory.TREE: 0.35,  # bark
    GeomCategory.CANOPY: 0.45,  # leaves are bright in the near infrared
    GeomCategory.POST: 0.40,  # concrete or galvanised steel
    GeomCategory.WIRE: 0.50,  # galvanised wire
    GeomCategory.TAG: 0.50,
    GeomCategory.OBSTACLE: 0.30,
}
"""Diffuse reflectivity at 905 nm by what a ray hit (typical values for these materials)."""

_REFLECTIVITY_BY_CATEGORY = np.zeros(max(int(c) for c in GeomCategory) + 1)
for _kind, _value in REFLECTIVITY_905NM.items():
    _REFLECTIVITY_BY_CATEGORY[int(_kind)] = _value

DETECTION_SOFTNESS_DB = 1.5
"""Width of the detection threshold: a return 1.5 dB below it is kept about a quarter of the
time (receiver noise)."""

_DETECTION_EXPONENT = 10.0 / (DETECTION_SOFTNESS_DB * np.log(10.0))

_NO_SHARE = np.zeros(0)
_NO_INTENSITY = np.zeros(0, np.uint8)

MIN_RETURNS_PER_THREAD = 4096
"""The power budget of a scan's returns, and the choice of the returns it keeps, are spread over
the caster's threads in blocks of at least this many (about 0.2 ms of work: a block costs tens
of microseconds to hand over)."""

MIN_EDGE_RAYS_PER_THREAD = 4096
"""So is the search for edges between consecutive firings, over a scan's rays."""

EDGE_MIN_M = 0.1
"""Consecutive firings of a laser on two objects this far apart in range straddle an edge."""

WIRE_SIGHT_TOLERANCE_M = 0.05
"""A ray aimed at a covered wire sees it if it meets that wire within this of its range."""


@dataclass(frozen=True)
class ChannelPattern:
    """Lasers of a spinning LiDAR in firing order.

    Attributes:
        name: Model name.
        elevation_deg: Elevation of each laser, in firing order.
        firing_interval_s: Time between consecutive lasers of one column.
    """

    name: str
    elevation_deg: tuple[float, ...]
    firing_interval_s: float

    @property
    def n_lasers(self) -> int:
        """Number of lasers (channels)."""
        return len(self.elevation_deg)

    @property
    def ring(self) -> np.ndarray:
        """Ring number of each laser in firing order (0 = lowest beam)."""
        return np.argsort(np.argsort(self.elevation_deg))


_VLP16 = (
    -15.0,
    1.0,
    -13.0,
    3.0,
    -11.0,
    5.0,
    -9.0,
    7.0,
    -7.0,
    9.0,
    -5.0,
    11.0,
    -3.0,
    13.0,
    -1.0,
    15.0,
)
_HDL32 = tuple(
    float(e)
    for pair in zip(
        np.round(-30.67 + 1.333 * np.arange(16), 2),
        np.round(-9.33 + 1.333 * np.arange(16), 2),
        strict=True,
    )
    for e in pair
)

PRESETS: dict[str, ChannelPattern] = {
    # Velodyne VLP-16: 16 lasers, -15..+15 deg in 2 deg steps, interleaved, 2.304 us apart.
    "vlp16": ChannelPattern("Velodyne VLP-16", _VLP16, 2.304e-6),
    # Leishen (LSLiDAR) C16, the NDT study's sensor: the VLP-16's interleaved elevations, but
    # its 16 lasers fire evenly over the 55.296 us firing cycle, 3.456 us apart (the vendor's
    # C16 decoder: a 110.592 us block of two firings, laser k at k/16 of a firing), where the
    # VLP-16 fires all 16 within 36.864 us and then recharges.
    "c16": ChannelPattern("Leishen C16", _VLP16, 55.296e-6 / 16),
    # Velodyne HDL-32E: 32 lasers, -30.67..+10.67 deg, interleaved, 1.152 us apart.
    "hdl32": ChannelPattern("Velodyne HDL-32E", _HDL32, 1.152e-6),
}


@dataclass(frozen=True, eq=False)
class LidarLabels:
    """What each point of a scan hit: for scoring only, never given to the nav stack."""

    category: np.ndarray
    element: np.ndarray


class Lidar(SensorBase):
    """Ray-cast spinning LiDAR at the robot's ``lidar`` site.

    Args:
        cfg: LiDAR section of the scenario.
        canopy: Canopy section (its porosity).
        raycaster: The orchard's ray caster.
        extrinsics: Pose of the LiDAR in base_link as the robot believes it (its calibration);
            rays are cast from the true ``lidar`` site.
        field: The field error sources (``realism.lidar``), or None for the ideal sensor.
        serial: The robot's serial, which fixes each laser's calibration errors.
        sway: The canopy's sway in the wind (``realism.wind``; with the field sensor's
            coherent canopy), or None for still air.
    """

    name = "lidar"

    def __init__(
        self,
        cfg: LidarConfig,
        canopy: CanopyConfig,
        raycaster: SceneRaycaster,
        extrinsics: Extrinsics,
        field: LidarErrorSourceConfig | None = None,
        serial: int = 0,
        sway: CanopySway | None = None,
        wires: tuple[np.ndarray, np.ndarray, float] | None = None,
        grass_height_m: float = 0.0,
        grass_penetration_m: float = 0.0,
    ) -> None:
        self.cfg = cfg
        self.grass_height_m = grass_height_m
        self.grass_penetration_m = grass_penetration_m
        self.field = field
        self.sway = sway
        self.rate_hz = cfg.rate_hz
        self.latency_s = cfg.latency_s
        self.porosity = canopy.porosity
        self.raycaster = raycaster
        self.extrinsics = extrinsics
        self.pattern = PRESETS[cfg.preset]
        self.sweep_s = 1.0 / cfg.rate_hz
        self._range_noise = GaussianNoise(cfg.range_noise_m)
        self.last_labels: LidarLabels | None = None

        n_lasers, n_cols = self.pattern.n_lasers, cfg.columns
        column = np.repeat(np.arange(n_cols), n_lasers)
        laser = np.tile(np.arange(n_lasers), n_cols)
        elevation = np.radians(np.asarray(self.pattern.elevation_deg))[laser]
        self.laser = laser
        self.range_offset_m = np.zeros(n_lasers)
        true_elevation = elevation
        if field is not None:
            unit = robot_rng(serial, "lidar lasers")
            error = np.radians(field.elevation_sd_deg) * unit.standard_normal(n_lasers)
            self.range_offset_m = field.range_offset_sd_m * unit.standard_normal(n_lasers)
            true_elevation = elevation + error[laser]
        self.azimuth_rad = 2.0 * np.pi * column / n_cols
        self.ring = self.pattern.ring[laser]
        column_period_s = self.sweep_s / n_cols
        self.time_offset_s = column * column_period_s + laser * self.pattern.firing_interval_s
        self.directions = _directions(elevation, self.azimuth_rad)
        """What the driver believes each firing's direction is (the points are made with it)."""
        cast = _directions(true_elevation, self.azimuth_rad)
        # Rays are column-major, so a group of columns is a contiguous block of rays.
        self.n_groups = cfg.pose_groups
        self.rays_per_group = n_lasers * n_cols // self.n_groups
        columns_per_group = n_cols // self.n_groups
        self.group_time_s = (np.arange(self.n_groups) + 0.5) * columns_per_group * column_period_s
        self._directions_grouped = cast.reshape(self.n_groups, self.rays_per_group, 3).astype(
            np.float32
        )
        self.wires: WireFootprint | None = None
        if field is not None and wires is not None and len(wires[0]):
            beam = BeamShape(
                field.beam_exit_width_m,
                field.beam_exit_height_m,
                field.beam_divergence_mrad * 1e-3,
                field.beam_divergence_vertical_mrad * 1e-3,
            )
            if beam.widest_m(cfg.max_range_m) > 0.0:
                # A whole wire's power against the threshold at 1 m, at normal incidence.
                at_1m = REFLECTIVITY_905NM[GeomCategory.WIRE] * field.rated_range_m**2 / 0.1
                reach_m = detectable_range_m(beam, wires[2], at_1m)
                self.wires = WireFootprint(
                    *wires, beam, min(reach_m, cfg.max_range_m), raycaster.threads
                )

    def reset(self, rng: np.random.Generator) -> None:
        """Nothing to draw at power-on."""
        self.last_labels = None

    def close(self) -> None:
        """Stop the wire filter's threads."""
        if self.wires is not None:
            self.wires.close()

    def truth(self) -> LidarLabels | None:
        """What each point of the last scan hit."""
        return self.last_labels

    def measure(self, state: SensorContext, rng: np.random.Generator) -> LidarScan:
        """The sweep that ends at ``state.stamp_s``."""
        scan, labels = self.measure_labelled(state, rng)
        self.last_labels = labels
        return scan

    def measure_labelled(
        self, state: SensorContext, rng: np.random.Generator
    ) -> tuple[LidarScan, LidarLabels]:
        """The sweep and, separately, what each of its points hit."""
        start = state.stamp_s - self.sweep_s
        origins_g, rotations_g = state.site_poses("lidar", start + self.group_time_s)
        origins = np.repeat(origins_g.astype(np.float32), self.rays_per_group, axis=0)
        world_dirs = (self._directions_grouped @ rotations_g.transpose(0, 2, 1)).reshape(-1, 3)
        field = self.field
        sway = self.sway
        if sway is not None:
            # The sway at mid-sweep of every cluster in range, looked up by those rays enter.
            shift_m = sway.displacement_of_all_m(
                self.raycaster.n_clusters,
                start + 0.5 * self.sweep_s,
                self.raycaster.clusters_within_reach(origins_g, self.cfg.max_range_m),
            )

        def cast(
            ray_origins: np.ndarray,
            ray_dirs: np.ndarray,
            ray_time_s: np.ndarray | None = None,
            max_range_m: float | np.ndarray | None = None,
        ) -> RayHits:
            return self.raycaster.cast(
                ray_origins,
                ray_dirs,
                self.cfg.max_range_m if max_range_m is None else max_range_m,
                self.porosity,
                rng,
                canopy_cell_m=None if field is None else field.canopy_cell_m,
                canopy_shift_m=None if sway is None or field is None else shift_m,
                ray_time_s=ray_time_s,
            )

        # Moving obstacles are met where they are when each ray fires.
        hits = cast(origins, world_dirs, start + self.time_offset_s)

        intensity = None
        if field is None:
            measured = self._range_noise.apply(hits.distance_m, 0.0, rng)
            returned = hits.hit
        else:
            if field.beam_divergence_mrad > 0.0 or field.beam_exit_width_m > 0.0:
                hits = self._footprint_returns(hits, rng)
            if self.wires is not None:
                hits = self._wire_returns(hits, origins, world_dirs, cast)
            if self.grass_height_m > 0.0:
                hits = self._grass_returns(hits, world_dirs, rng)
            measured, returned, intensity = self._field_returns(hits, world_dirs, rng)
        dropout_draws = rng.random(len(measured))
        ray_intensity = _NO_INTENSITY if intensity is None else intensity
        # Each firing is kept or not on its own: the blocks' returns, joined in order, are the
        # scan's.
        points, r, ring, azimuth, offset, kept_intensity, category, element = (
            self.raycaster.blocks.concatenated(
                lambda a, b: kept_returns(
                    returned[a:b],
                    measured[a:b],
                    self.cfg.min_range_m,
                    self.cfg.max_range_m,
                    dropout_draws[a:b],
                    self.cfg.dropout_probability,
                    self.directions[a:b],
                    self.ring[a:b],
                    self.azimuth_rad[a:b],
                    self.time_offset_s[a:b],
                    ray_intensity[a:b],
                    hits.face[a:b],
                    hits.face_category,
                    hits.face_element,
                ),
                len(measured),
                MIN_RETURNS_PER_THREAD,
            )
        )
        scan = LidarScan(
            stamp_s=start,
            sweep_duration_s=self.sweep_s,
            points_m=points,
            range_m=r,
            ring=ring,
            azimuth_rad=azimuth,
            time_offset_s=offset,
            extrinsics=self.extrinsics,
            intensity=None if intensity is None else kept_intensity,
        )
        return scan, LidarLabels(category, element)

    def _footprint_returns(self, hits: RayHits, rng: np.random.Generator) -> RayHits:
        """The returns of beams with a footprint: mixed pixels where one straddles an edge.

        Between two consecutive firings of a laser that hit different objects at ranges more
        than ``EDGE_MIN_M`` apart lies an edge, at a uniformly drawn angle within the azimuth
        step. A footprint as wide as the beam at the edge's range (``beam_exit_width_m`` plus
        ``beam_divergence_mrad`` times the range) centred on a firing overlaps the far side of
        an edge less than half its width away by the share beyond it; the two
        surfaces' powers (share x reflectivity / range^2) merge into one return at their
        power-weighted range when they are within ``pulse_resolution_m``, else the stronger
        one is returned. On average ``width / step`` firings per edge are affected (the width
        as an angle at the edge's range).
        """
        assert self.field is not None
        field = self.field
        n_lasers = self.pattern.n_lasers
        # Two different objects: an oblique wall's ranges also step between firings.
        cols, lasers, next_cols = self.raycaster.blocks.concatenated(
            lambda first, stop: footprint_edges_block(
                first,
                stop,
                hits.distance_m,
                hits.face,
                hits.face_category,
                hits.face_element,
                n_lasers,
                EDGE_MIN_M,
            ),
            len(hits.distance_m) // n_lasers,
            MIN_EDGE_RAYS_PER_THREAD // n_lasers,
        )
        if len(cols) == 0:
            return hits
        step_rad = 2.0 * np.pi / self.cfg.columns
        edge_at = rng.uniform(0.0, step_rad, len(cols))  # from the firing before the edge
        new_distance, new_face = footprint_mix(
            cols,
            lasers,
            next_cols,
            edge_at,
            step_rad,
            hits.distance_m,
            hits.face,
            hits.face_category,
            _REFLECTIVITY_BY_CATEGORY,
            n_lasers,
            field.beam_divergence_mrad * 1e-3,
            field.beam_exit_width_m,
            field.pulse_resolution_m,
        )
        return dataclasses.replace(hits, distance_m=new_distance, face=new_face)

    def _wire_returns(
        self,
        hits: RayHits,
        origins: np.ndarray,
        world_dirs: np.ndarray,
        cast: Callable[..., RayHits],
    ) -> RayHits:
        """Returns from the wires inside each firing's footprint (:mod:`.wire_footprint`).

        A wire the footprint covers, in sight of the sensor (a ray ``cast`` at it meets that
        wire), competes with the firing's own return by power, as across an edge.
        """
        assert self.field is not None and self.wires is not None
        covered = self.wires.covered(origins, world_dirs, hits.distance_m)
        if len(covered.ray) == 0:
            return hits
        # Cast no farther than the wire (and a margin well beyond float32 rounding): what lies
        # past it cannot make it visible, and each restart through the leaves there costs a
        # pass.
        seen = cast(
            origins[covered.ray],
            covered.aim.astype(np.float32),
            max_range_m=covered.range_m + 2.0 * WIRE_SIGHT_TOLERANCE_M,
        )
        category, element = seen.labels()
        visible = (
            (category == GeomCategory.WIRE)
            & (element == covered.wire)
            & (np.abs(seen.distance_m - covered.range_m) < WIRE_SIGHT_TOLERANCE_M)
        )
        ray, share = covered.ray[visible], covered.share[visible]
        r_wire, face_wire = seen.distance_m[visible], seen.face[visible]
        r_own, face_own = hits.distance_m[ray], hits.face[ray]
        has_own = face_own >= 0
        p_wire = share * REFLECTIVITY_905NM[GeomCategory.WIRE] / r_wire**2
        reflectivity_own = _REFLECTIVITY_BY_CATEGORY[hits.face_category[face_own]]
        r_own_safe = np.where(has_own, r_own, 1.0)
        p_own = np.where(has_own, (1.0 - share) * reflectivity_own / r_own_safe**2, 0.0)
        merged = has_own & (np.abs(r_wire - r_own_safe) < self.field.pulse_resolution_m)
        mixed = (p_wire * r_wire + p_own * r_own_safe) / (p_wire + p_own)
        stronger = p_wire > p_own
        distance = hits.distance_m.copy()
        face = hits.face.copy()
        distance[ray] = np.where(merged, mixed, np.where(stronger, r_wire, r_own))
        face[ray] = np.where(stronger, face_wire, face_own)
        # The power the return carries, against the whole beam on the surface it is labelled
        # with at the range it is measured at (the detection and intensity use it).
        chosen = np.where(
            stronger,
            REFLECTIVITY_905NM[GeomCategory.WIRE] / r_wire**2,
            reflectivity_own / r_own_safe**2,
        )
        received = np.where(merged, p_wire + p_own, np.where(stronger, p_wire, p_own))
        power_share = (
            np.ones(len(distance)) if hits.power_share is None else hits.power_share.copy()
        )
        power_share[ray] = np.minimum(received / chosen, 1.0)
        return dataclasses.replace(hits, distance_m=distance, face=face, power_share=power_share)

    def _grass_returns(
        self, hits: RayHits, world_dirs: np.ndarray, rng: np.random.Generator
    ) -> RayHits:
        """Ground returns from inside the grass (:class:`~orchard_sim.config.GroundPatchConfig`).

        Each return comes from an exponential depth below the grass top, clipped at the
        soil: ``height_above_soil / sin(grazing)`` before the soil along the ray.
        """
        idx = rays_on(hits.face, hits.face_category, int(GeomCategory.GROUND))
        if len(idx) == 0:
            return hits
        depth = rng.exponential(max(self.grass_penetration_m, 1e-9), len(idx))
        distance = grass_ranges(
            idx,
            hits.distance_m,
            hits.face,
            self.raycaster.face_normal,
            np.ascontiguousarray(world_dirs, dtype=float),
            depth,
            self.grass_height_m,
        )
        return dataclasses.replace(hits, distance_m=distance)

    def _field_returns(
        self, hits: RayHits, world_dirs: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measured range, whether a return is detected, and its intensity (field sensor)."""
        assert self.field is not None
        field = self.field
        # Only rays that hit something have a range and need a power budget.
        idx = np.flatnonzero(hits.hit)
        normal_draws = rng.standard_normal(len(idx))
        uniform_draws = rng.random(len(idx))
        n_rays = len(hits.distance_m)
        measured = np.full(n_rays, np.inf)
        returned = np.zeros(n_rays, np.bool_)
        intensity = np.zeros(n_rays, np.uint8)
        dirs = np.ascontiguousarray(world_dirs, dtype=float)
        share = _NO_SHARE if hits.power_share is None else hits.power_share
        self.raycaster.blocks.run(
            lambda start, stop: field_returns_block(
                start,
                stop,
                idx,
                hits.face,
                hits.distance_m,
                self.laser,
                self.range_offset_m,
                dirs,
                self.raycaster.face_normal,
                hits.face_category,
                _REFLECTIVITY_BY_CATEGORY,
                share,
                self.cfg.range_noise_m,
                field.range_noise_per_m,
                field.rated_range_m,
                _DETECTION_EXPONENT,
                normal_draws,
                uniform_draws,
                measured,
                returned,
                intensity,
            ),
            len(idx),
            MIN_RETURNS_PER_THREAD,
        )
        return measured, returned, intensity


def _directions(elevation_rad: np.ndarray, azimuth_rad: np.ndarray) -> np.ndarray:
    """Unit vectors (N, 3) in the sensor frame of firings at these elevations and azimuths."""
    return np.column_stack(
        [
            np.cos(elevation_rad) * np.cos(azimuth_rad),
            np.cos(elevation_rad) * np.sin(azimuth_rad),
            np.sin(elevation_rad),
        ]
    )
