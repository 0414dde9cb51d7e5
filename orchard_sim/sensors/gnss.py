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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nav_stack.geometry import GeodeticOrigin, enu_to_geodetic, geodetic_to_enu
from nav_stack.messages import FixQuality, GnssFix
from orchard_sim.config import CanopyConfig, GnssConfig
from orchard_sim.sensors.base import SensorBase, SensorContext
from orchard_sim.sensors.noise import GaussMarkov
from orchard_sim.sensors.raycast import SceneRaycaster

SKY_RANGE_M = 150.0
"""Rays towards satellites are cast this far: beyond it nothing of the orchard stands."""

FLOAT_WANDER_TIME_CONSTANT_S = 10.0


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


def draw_sky(cfg: GnssConfig, rng: np.random.Generator) -> Sky:
    """A sky of ``n_satellites`` above the elevation mask, uniform over the visible dome."""
    mask = np.radians(cfg.elevation_mask_deg)
    # Uniform over the spherical cap above the mask: sin(elevation) uniform.
    sin_el = rng.uniform(np.sin(mask), 1.0, cfg.n_satellites)
    return Sky(rng.uniform(0.0, 2.0 * np.pi, cfg.n_satellites), np.arcsin(sin_el))


@dataclass(frozen=True)
class SkyView:
    """How the antenna sees the sky at one instant."""

    clear: int
    attenuated: int
    blocked: int

    @property
    def usable(self) -> int:
        """Satellites whose signal reaches the antenna."""
        return self.clear + self.attenuated

    @property
    def blocked_fraction(self) -> float:
        """Blocked sky, counting attenuated satellites as half blocked."""
        total = self.clear + self.attenuated + self.blocked
        return (self.blocked + 0.5 * self.attenuated) / total if total else 1.0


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
    """

    name = "gnss"

    def __init__(self, cfg: GnssConfig, canopy: CanopyConfig, raycaster: SceneRaycaster) -> None:
        self.cfg = cfg
        self.rate_hz = cfg.rate_hz
        self.latency_s = cfg.latency_s
        self.porosity = canopy.porosity
        self.raycaster = raycaster
        self.dt_s = 1.0 / cfg.rate_hz
        self.sky = Sky(np.zeros(0), np.zeros(0))
        self._multipath = GaussMarkov(cfg.multipath_time_constant_s)
        self._wander = GaussMarkov(FLOAT_WANDER_TIME_CONSTANT_S)
        self.last_view: SkyView | None = None
        self.last_error_enu_m = np.zeros(3)

    def reset(self, rng: np.random.Generator) -> None:
        """Power-on: a new sky, a converged fix if conditions allow."""
        self.sky = draw_sky(self.cfg, rng)
        self._multipath.reset()
        self._wander.reset()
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

    def look(self, antenna_m: np.ndarray, rng: np.random.Generator) -> SkyView:
        """Cast rays from the antenna to every satellite."""
        n = len(self.sky.azimuth_rad)
        if n == 0:
            return SkyView(0, 0, 0)
        hits = self.raycaster.cast(
            np.tile(antenna_m, (n, 1)), self.sky.directions_enu(), SKY_RANGE_M, self.porosity, rng
        )
        blocked = int(hits.hit.sum())
        attenuated = int((~hits.hit & (hits.leaf_layers > 0)).sum())
        return SkyView(n - blocked - attenuated, attenuated, blocked)

    def _lose_fix(self, rng: np.random.Generator) -> None:
        self._fixed = False
        self._good_for_s = 0.0
        self._needed_s = self.cfg.time_to_fix_s * rng.uniform(0.5, 1.5)

    def _quality(self, view: SkyView, rng: np.random.Generator) -> FixQuality:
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
        view = self.look(antenna, rng)
        self.last_view = view
        quality = self._quality(view, rng)
        crowding = view.blocked_fraction / 0.5
        multipath = self._multipath.step(cfg.multipath_sigma_m * crowding, self.dt_s, rng)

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
            error = sigma * rng.standard_normal(3) + multipath + wrong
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
            error = wander + 0.6 * sigma * rng.standard_normal(3) + multipath
        self.last_error_enu_m = error
        lat, lon, height = enu_to_geodetic(antenna + error, site_origin(cfg))
        return GnssFix(
            state.stamp_s, float(lat), float(lon), float(height), quality, view.usable, sigma
        )


def fix_to_enu(fix: GnssFix, cfg: GnssConfig) -> np.ndarray:
    """Convert a fix back to the orchard's ENU frame (for scoring and tests)."""
    return geodetic_to_enu(fix.latitude_deg, fix.longitude_deg, fix.height_m, site_origin(cfg))


def site_origin(cfg: GnssConfig) -> GeodeticOrigin:
    """The orchard's geodetic origin (latitude, longitude in degrees, height in metres)."""
    return (cfg.origin_latitude_deg, cfg.origin_longitude_deg, cfg.origin_height_m)
