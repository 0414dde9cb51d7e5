"""An RTK GNSS receiver whose view of the sky is masked by the orchard.

At each fix the sensor casts a ray from the antenna towards every satellite of a fixed sky.
A ray that meets a trunk, post, wire or the ground, or is stopped by leaves, is *blocked*; one
that passes through leaves is *attenuated* (usable for a float or single solution, not for
fixing ambiguities); one that meets nothing is *clear*. The counts drive the fix state:

- RTK fixed when at least ``rtk_min_clear`` satellites are clear, after ``time_to_fix_s``
  (randomised) of such conditions once the fix was lost; a fix is also lost at random (cycle
  slips under leaves) at ``fix_loss_rate_per_s`` times the square of the blocked sky over
  half the sky;
- otherwise float with ``float_min_usable`` usable satellites, single with
  ``single_min_usable``, else none.

Errors: white noise of the state's SD, a multipath bias (first-order Gauss-Markov) that grows
with the blocked part of the sky, wander of float and single solutions, and occasional wrong
fixes near trees (a wrong integer ambiguity: an offset of decimetres held for seconds while the
receiver still reports a fix). The output is what a receiver gives: latitude, longitude,
ellipsoidal height (WGS-84, via pymap3d from the orchard's geodetic origin), quality, the
satellites used and the SDs it reports.

Under field realism (``realism.gnss``, :class:`~orchard_sim.config.GnssErrorSourceConfig`)
the receiver is the one a field shows: each satellite's C/N0 falls with elevation and with
what the leaves block (a cluster of porosity p passes p of the power, so the clear count
changes with porosity); rays are cast through every leaf, and a satellite is clear above the
fixing threshold, attenuated above the tracking one, else blocked. The fixed solution's error
is mostly a Gauss-Markov process with a correlation time of minutes, the reported SD is a
fraction of the true one, the receiver needs a time to first fix and to RTK convergence after
power-on, the correction link drops out (after ``correction_timeout_s`` of an outage the
receiver falls back to a single solution and must fix again), and the satellites move across
the sky. A satellite whose direct path a trunk or post blocks may still be tracked off a
trunk or post behind the antenna (NLOS): it counts as usable but not clear, and its long
range biases float and single solutions by the C/N0-weighted least-squares projection of
the extra path, after the receiver's fault exclusion has left out ranges that disagree by
more than ``raim_exclusion_m`` (:func:`code_solution_bias`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nav_stack.geometry import GeodeticOrigin, enu_to_geodetic, geodetic_to_enu
from nav_stack.messages import FixQuality, GnssFix
from orchard_sim.config import CanopyConfig, GnssConfig, GnssErrorSourceConfig
from orchard_sim.sensors.base import SensorBase, SensorContext
from orchard_sim.sensors.noise import GaussMarkov
from orchard_sim.sensors.raycast import MAX_LEAF_LAYERS, SceneRaycaster
from orchard_sim.world.geometry import GeomCategory

SKY_RANGE_M = 150.0
"""Rays towards satellites are cast this far: beyond it nothing of the orchard stands."""

FLOAT_WANDER_TIME_CONSTANT_S = 10.0

_REFLECTORS = (int(GeomCategory.TREE), int(GeomCategory.POST))
"""What a GNSS signal reflects off towards the antenna (vertical trunks and posts)."""


@dataclass(frozen=True)
class Sky:
    """Satellite directions: azimuth clockwise from north and elevation, radians."""

    azimuth_rad: np.ndarray
    elevation_rad: np.ndarray

    def directions_enu(self) -> np.ndarray:
        """(N, 3) unit vectors towards the satellites."""
        ce = np.cos(self.elevation_rad)
        return np.column_stack(
            [
                ce * np.sin(self.azimuth_rad),
                ce * np.cos(self.azimuth_rad),
                np.sin(self.elevation_rad),
            ]
        )


def moved_sky(sky: Sky, rate_rad_per_s: float, heading_rad: np.ndarray, time_s: float) -> Sky:
    """The sky ``time_s`` after ``sky``.

    Each satellite moves at ``rate_rad_per_s`` along its own direction ``heading_rad`` on the
    dome (0 = rising straight up, pi / 2 = eastwards).
    """
    travel = rate_rad_per_s * time_s
    elevation = np.clip(sky.elevation_rad + travel * np.cos(heading_rad), -np.pi / 2, np.pi / 2)
    azimuth = sky.azimuth_rad + travel * np.sin(heading_rad) / np.maximum(np.cos(elevation), 0.05)
    return Sky(azimuth % (2.0 * np.pi), elevation)


def draw_sky(cfg: GnssConfig, rng: np.random.Generator) -> Sky:
    """A sky of ``n_satellites`` above the elevation mask, uniform over the visible dome."""
    mask = np.radians(cfg.elevation_mask_deg)
    # Uniform over the spherical cap above the mask: sin(elevation) uniform.
    sin_el = rng.uniform(np.sin(mask), 1.0, cfg.n_satellites)
    return Sky(rng.uniform(0.0, 2.0 * np.pi, cfg.n_satellites), np.arcsin(sin_el))


@dataclass(frozen=True)
class SkyView:
    """How the antenna sees the sky at one instant.

    ``nlos`` satellites have their direct path blocked but are tracked off a reflector;
    ``nlos_bias_enu_m`` is the error their long ranges put into a code solution.
    """

    clear: int
    attenuated: int
    blocked: int
    nlos: int = 0
    nlos_bias_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def usable(self) -> int:
        """Satellites whose signal reaches the antenna (directly or reflected)."""
        return self.clear + self.attenuated + self.nlos

    @property
    def blocked_fraction(self) -> float:
        """Sky whose direct path is blocked, counting attenuated satellites as half blocked."""
        total = self.clear + self.attenuated + self.blocked + self.nlos
        return (self.blocked + self.nlos + 0.5 * self.attenuated) / total if total else 1.0


def nlos_extra_path_m(reflector_distance_m: np.ndarray, elevation_rad: np.ndarray) -> np.ndarray:
    """Extra path of a signal reflected off a vertical surface.

    The reflector is ``reflector_distance_m`` from the antenna along the mirror direction (the
    satellite's azimuth reversed, same elevation): L (1 + cos 2e), i.e. 2 d cos e for the
    horizontal distance d.
    """
    return reflector_distance_m * (1.0 + np.cos(2.0 * elevation_rad))


def code_solution_bias(
    directions_enu: np.ndarray,
    range_bias_m: np.ndarray,
    cn0_dbhz: np.ndarray | None = None,
    exclusion_m: float = np.inf,
) -> np.ndarray:
    """Position error (ENU) of a weighted least-squares code solution with biased ranges.

    The first three of (G^T W G)^-1 G^T W b, rows G = [-u, 1] (u towards the satellite; the
    last unknown is the receiver clock), weights W proportional to each signal's C/N0 (linear;
    equal when not given), as receivers weight their ranges. Fault exclusion as a receiver's
    RAIM does it: while a range's residual exceeds ``exclusion_m`` and more than five remain,
    the worst is left out and the solution made again. Zero with fewer than four satellites
    or no bias.
    """
    keep = np.ones(len(directions_enu), dtype=bool)
    weight = np.ones(len(keep)) if cn0_dbhz is None else 10.0 ** (np.asarray(cn0_dbhz) / 10.0)
    while keep.sum() >= 4 and np.any(range_bias_m[keep]):
        design = np.column_stack([-directions_enu[keep], np.ones(int(keep.sum()))])
        root_w = np.sqrt(weight[keep] / weight[keep].max())
        solution, *_ = np.linalg.lstsq(
            design * root_w[:, None], range_bias_m[keep] * root_w, rcond=None
        )
        residual = np.abs(range_bias_m[keep] - design @ solution)
        worst = int(np.argmax(residual))
        if residual[worst] <= exclusion_m or keep.sum() <= 5:
            return np.asarray(solution[:3])
        keep[np.flatnonzero(keep)[worst]] = False
    return np.zeros(3)


@dataclass(frozen=True)
class GnssTruth:
    """Truth beside a fix: its error (ENU, NaN when there is no fix) and the sky view."""

    error_enu_m: np.ndarray
    view: SkyView


class Gnss(SensorBase):
    """The GNSS receiver at the robot's ``gnss_antenna`` site.

    Args:
        cfg: GNSS section of the scenario.
        canopy: Canopy section (its porosity attenuates signals).
        raycaster: The orchard's ray caster.
        field: The field error sources (``realism.gnss``), or None for the ideal receiver.
    """

    name = "gnss"

    def __init__(
        self,
        cfg: GnssConfig,
        canopy: CanopyConfig,
        raycaster: SceneRaycaster,
        field: GnssErrorSourceConfig | None = None,
    ) -> None:
        self.cfg = cfg
        self.field = field
        self.rate_hz = cfg.rate_hz
        self.latency_s = cfg.latency_s
        self.porosity = canopy.porosity
        self.raycaster = raycaster
        self.dt_s = 1.0 / cfg.rate_hz
        self.sky = Sky(np.zeros(0), np.zeros(0))
        self._multipath = GaussMarkov(cfg.multipath_time_constant_s)
        self._wander = GaussMarkov(FLOAT_WANDER_TIME_CONSTANT_S)
        self._correlated = GaussMarkov(field.fixed_correlation_time_s if field else 1.0)
        self._sky_heading_rad = np.zeros(0)
        self.last_view: SkyView | None = None
        self.last_error_enu_m = np.zeros(3)
        self.last_true_sigma_m = np.zeros(3)
        self.sky_lost = False
        """A fault (``gnss_outage``): no satellite reaches the antenna."""
        self.corrections_lost = False
        """A fault (``rtk_lost``): no RTK corrections arrive."""

    def reset(self, rng: np.random.Generator) -> None:
        """Power-on: a new sky, a converged fix if conditions allow (ideal) or none yet."""
        self.sky = draw_sky(self.cfg, rng)
        self._multipath.reset()
        self._wander.reset()
        self._correlated.reset()
        self._outage_left_s = 0.0
        self._correction_age_s = 0.0
        if self.field is not None:
            self._sky_heading_rad = rng.uniform(0.0, 2.0 * np.pi, len(self.sky.azimuth_rad))
            # The correlated error starts from its stationary distribution.
            self._correlated.value = rng.standard_normal(3)
        self._fixed = True
        self._good_for_s = 0.0
        self._needed_s = 0.0
        self._wrong_offset = np.zeros(3)
        self._wrong_left_s = 0.0
        self.last_view = None

    def truth(self) -> GnssTruth:
        """The true error of the last fix and the sky view it was computed from."""
        view = self.last_view or SkyView(0, 0, 0)
        return GnssTruth(self.last_error_enu_m.copy(), view)

    def sky_at(self, time_s: float) -> Sky:
        """The satellites above the elevation mask at ``time_s`` (moving under field realism)."""
        if self.field is None or self.field.sky_rate_deg_per_min == 0.0:
            return self.sky
        rate = np.radians(self.field.sky_rate_deg_per_min) / 60.0
        sky = moved_sky(self.sky, rate, self._sky_heading_rad, time_s)
        up = sky.elevation_rad >= np.radians(self.cfg.elevation_mask_deg)
        return Sky(sky.azimuth_rad[up], sky.elevation_rad[up])

    def look(self, antenna_m: np.ndarray, rng: np.random.Generator, time_s: float = 0.0) -> SkyView:
        """Cast rays from the antenna to every satellite."""
        sky = self.sky_at(time_s)
        n = len(sky.azimuth_rad)
        if n == 0:
            return SkyView(0, 0, 0)
        if self.field is not None:
            return self._look_by_signal(antenna_m, sky, rng, time_s)
        hits = self.raycaster.cast(
            np.tile(antenna_m, (n, 1)),
            sky.directions_enu(),
            SKY_RANGE_M,
            self.porosity,
            rng,
            ray_time_s=np.full(n, time_s),
        )
        blocked = int(hits.hit.sum())
        attenuated = int((~hits.hit & (hits.leaf_layers > 0)).sum())
        return SkyView(n - blocked - attenuated, attenuated, blocked)

    def carrier_to_noise_dbhz(self, sky: Sky, leaf_layers: np.ndarray) -> np.ndarray:
        """C/N0 of each satellite: higher towards zenith, minus what the leaves block."""
        assert self.field is not None
        f = self.field
        sin_mask = np.sin(np.radians(self.cfg.elevation_mask_deg))
        up = np.clip((np.sin(sky.elevation_rad) - sin_mask) / (1.0 - sin_mask), 0.0, 1.0)
        open_sky = f.horizon_cn0_dbhz + (f.zenith_cn0_dbhz - f.horizon_cn0_dbhz) * up
        with np.errstate(divide="ignore"):
            per_layer_db = -10.0 * np.log10(self.porosity) if self.porosity < 1.0 else 0.0
        return open_sky - np.where(leaf_layers > 0, leaf_layers * per_layer_db, 0.0)

    def _look_by_signal(
        self, antenna_m: np.ndarray, sky: Sky, rng: np.random.Generator, time_s: float
    ) -> SkyView:
        assert self.field is not None
        n = len(sky.azimuth_rad)
        # Through every leaf (porosity 1) to count the clusters each signal crosses; a person
        # or vehicle beside the antenna blocks where it stands at the epoch.
        hits = self.raycaster.cast(
            np.tile(antenna_m, (n, 1)),
            sky.directions_enu(),
            SKY_RANGE_M,
            1.0,
            rng,
            ray_time_s=np.full(n, time_s),
        )
        solid = hits.hit & (hits.leaf_layers < MAX_LEAF_LAYERS)
        cn0 = self.carrier_to_noise_dbhz(sky, hits.leaf_layers.astype(float))
        clear = ~solid & (cn0 >= self.field.fix_cn0_dbhz)
        tracked = ~solid & (cn0 >= self.field.track_cn0_dbhz)
        extra_m = np.zeros(n)
        if self.field.nlos_max_range_m > 0.0:
            reflectable = np.flatnonzero(solid & np.isin(hits.category, _REFLECTORS))
            if len(reflectable):
                extra_m[reflectable], cn0[reflectable] = self._reflected_extra_path(
                    antenna_m, sky, reflectable, rng
                )
        nlos = extra_m > 0.0
        used = tracked | nlos
        bias = code_solution_bias(
            sky.directions_enu()[used], extra_m[used], cn0[used], self.field.raim_exclusion_m
        )
        return SkyView(
            int(clear.sum()),
            int((tracked & ~clear).sum()),
            int((~used).sum()),
            int(nlos.sum()),
            (float(bias[0]), float(bias[1]), float(bias[2])),
        )

    def _reflected_extra_path(
        self, antenna_m: np.ndarray, sky: Sky, satellites: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Extra path (0 where none reaches) and C/N0 of each satellite's reflection.

        Reflectors are looked for along the mirror direction (the satellite's azimuth reversed,
        where a vertical surface facing the satellite sends its signal back) within
        ``nlos_max_range_m``; the surface hit must send the signal to the antenna within
        ``nlos_max_incidence_deg`` (an inclined leader sends it elsewhere), see the satellite
        itself, and the reflected signal must stay above the tracking C/N0.
        """
        assert self.field is not None
        f = self.field
        towards = sky.directions_enu()[satellites]
        mirror = towards * np.array([-1.0, -1.0, 1.0])
        k = len(satellites)
        back = self.raycaster.cast(np.tile(antenna_m, (k, 1)), mirror, f.nlos_max_range_m, 1.0, rng)
        # Specular: the signal arriving along -towards leaves the surface along
        # -towards + 2 (towards . n) n, which must point back at the antenna (along -mirror).
        normal = self.raycaster.face_normal[np.maximum(back.face, 0)].astype(float)
        along = np.einsum("ij,ij->i", towards, normal)
        reflected = -towards + 2.0 * along[:, None] * normal
        to_antenna = -np.einsum("ij,ij->i", reflected, mirror)
        reflects = (
            back.hit
            & np.isin(back.category, _REFLECTORS)
            & (back.leaf_layers < MAX_LEAF_LAYERS)
            & (to_antenna >= np.cos(np.radians(f.nlos_max_incidence_deg)))
        )
        distance = np.where(reflects, back.distance_m, 0.0)
        # The reflector's own view of the satellite (the incoming leg).
        start = antenna_m + mirror * distance[:, None] + towards * 0.05
        leg = self.raycaster.cast(start, towards, SKY_RANGE_M, 1.0, rng)
        reflects &= ~(leg.hit & (leg.leaf_layers < MAX_LEAF_LAYERS))
        layers = (back.leaf_layers + leg.leaf_layers).astype(float)
        seen = Sky(sky.azimuth_rad[satellites], sky.elevation_rad[satellites])
        cn0 = self.carrier_to_noise_dbhz(seen, layers) - f.nlos_reflection_loss_db
        reflects &= cn0 >= f.track_cn0_dbhz
        return np.where(reflects, nlos_extra_path_m(distance, seen.elevation_rad), 0.0), cn0

    def _lose_fix(self, rng: np.random.Generator) -> None:
        self._fixed = False
        self._good_for_s = 0.0
        self._needed_s = self.cfg.time_to_fix_s * rng.uniform(0.5, 1.5)

    def _link_up(self, rng: np.random.Generator) -> bool:
        """Advance the correction link by one epoch; False once corrections are too old."""
        assert self.field is not None
        f = self.field
        if self._outage_left_s > 0.0:
            self._outage_left_s -= self.dt_s
            self._correction_age_s += self.dt_s
        else:
            self._correction_age_s = 0.0
            if rng.random() < f.link_outage_rate_per_s * self.dt_s:
                self._outage_left_s = rng.exponential(f.link_outage_mean_s)
        return self._correction_age_s <= f.correction_timeout_s

    def _quality(self, view: SkyView, rng: np.random.Generator, time_s: float = 0.0) -> FixQuality:
        quality = self._unlimited_quality(view, rng)
        if self.corrections_lost:  # a fault: a standalone solution, the fix to be found again
            if self._fixed:
                self._lose_fix(rng)
            self._good_for_s = 0.0  # no fixing without corrections
            return FixQuality.SINGLE if quality != FixQuality.NONE else quality
        if self.field is None:
            return quality
        f = self.field
        link_up = self._link_up(rng)
        if time_s < f.time_to_first_fix_s:
            return FixQuality.NONE
        if not link_up:  # no corrections: a standalone solution, and the fix must be found again
            if self._fixed:
                self._lose_fix(rng)
            return FixQuality.SINGLE if quality != FixQuality.NONE else quality
        if time_s < f.time_to_first_fix_s + f.rtk_convergence_s and quality == FixQuality.RTK_FIXED:
            return FixQuality.RTK_FLOAT  # ambiguities still converging after power-on
        return quality

    def _unlimited_quality(self, view: SkyView, rng: np.random.Generator) -> FixQuality:
        cfg = self.cfg
        crowding = view.blocked_fraction / 0.5
        slip = rng.random() < cfg.fix_loss_rate_per_s * crowding**2 * self.dt_s
        if self._fixed and (slip or view.clear < cfg.rtk_min_clear):
            self._lose_fix(rng)
        if view.clear >= cfg.rtk_min_clear:
            if not self._fixed:
                self._good_for_s += self.dt_s
                if self._good_for_s >= self._needed_s:
                    self._fixed = True
            if self._fixed:
                return FixQuality.RTK_FIXED
        if view.usable >= cfg.float_min_usable:
            return FixQuality.RTK_FLOAT
        if view.usable >= cfg.single_min_usable:
            return FixQuality.SINGLE
        return FixQuality.NONE

    def measure(self, state: SensorContext, rng: np.random.Generator) -> GnssFix:
        """The fix at ``state.stamp_s``."""
        cfg = self.cfg
        antenna, _ = state.site_poses("gnss_antenna", np.array([state.stamp_s]))
        antenna = antenna[0]
        view = self.look(antenna, rng, state.stamp_s)
        if self.sky_lost:
            view = SkyView(0, 0, view.usable + view.blocked)
        self.last_view = view
        quality = self._quality(view, rng, state.stamp_s)
        crowding = view.blocked_fraction / 0.5
        multipath = self._multipath.step(cfg.multipath_sigma_m * crowding, self.dt_s, rng)
        correlated = None if self.field is None else self._correlated.step(1.0, self.dt_s, rng)

        if quality == FixQuality.RTK_FIXED:
            h, v = cfg.fixed_sigma_m
            sigma = np.array([h, h, v]) * (1.0 + view.blocked_fraction)
            self._wander.reset()
            if self._wrong_left_s <= 0.0 and rng.random() < (
                cfg.wrong_fix_rate_per_s * crowding * self.dt_s
            ):
                self._wrong_left_s = rng.uniform(2.0, 10.0)
                self._wrong_offset = np.array([*rng.normal(0.0, cfg.wrong_fix_offset_m, 2), 0.0])
            wrong = self._wrong_offset if self._wrong_left_s > 0.0 else np.zeros(3)
            self._wrong_left_s -= self.dt_s
            if self.field is None or correlated is None:
                noise = sigma * rng.standard_normal(3)
            else:
                share = self.field.fixed_correlated_fraction
                noise = sigma * (
                    np.sqrt(share) * correlated + np.sqrt(1.0 - share) * rng.standard_normal(3)
                )
            error = noise + multipath + wrong
        else:
            self._wrong_left_s = 0.0
            if quality == FixQuality.NONE:
                self.last_error_enu_m = np.full(3, np.nan)
                return GnssFix(
                    state.stamp_s,
                    float("nan"),
                    float("nan"),
                    float("nan"),
                    quality,
                    view.usable,
                    np.full(3, np.inf),
                )
            h, v = cfg.float_sigma_m if quality == FixQuality.RTK_FLOAT else cfg.single_sigma_m
            sigma = np.array([h, h, v]) * (1.0 + view.blocked_fraction)
            # Float and single solutions wander slowly rather than jump each epoch.
            wander = self._wander.step(0.8 * sigma, self.dt_s, rng)
            nlos = np.asarray(view.nlos_bias_enu_m)
            error = wander + 0.6 * sigma * rng.standard_normal(3) + multipath + nlos
        self.last_error_enu_m = error
        self.last_true_sigma_m = sigma
        reported = sigma if self.field is None else sigma * self.field.reported_sigma_ratio
        lat, lon, height = enu_to_geodetic(antenna + error, site_origin(cfg))
        return GnssFix(
            state.stamp_s, float(lat), float(lon), float(height), quality, view.usable, reported
        )


def fix_to_enu(fix: GnssFix, cfg: GnssConfig) -> np.ndarray:
    """Convert a fix back to the orchard's ENU frame (for scoring and tests)."""
    return geodetic_to_enu(fix.latitude_deg, fix.longitude_deg, fix.height_m, site_origin(cfg))


def site_origin(cfg: GnssConfig) -> GeodeticOrigin:
    """The orchard's geodetic origin (latitude, longitude in degrees, height in metres)."""
    return (cfg.origin_latitude_deg, cfg.origin_longitude_deg, cfg.origin_height_m)
