"""GNSS: open sky gives RTK fixes of the configured accuracy; canopy degrades; exact geodesy."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
import trimesh

from nav_stack.messages import FixQuality
from orchard_sim.config import CanopyConfig, GnssConfig, OrchardConfig
from orchard_sim.sensors.gnss import Gnss, fix_to_enu
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.mesh import static_mesh
from tests.sensors.stubs import mesh_scene, still


def fixes(gnss: Gnss, track, seconds: float, seed: int):
    rng = np.random.default_rng(seed)
    gnss.reset(rng)
    out = []
    for k in range(1, round(seconds * gnss.rate_hz) + 1):
        track.stamp_s = k / gnss.rate_hz
        out.append(gnss.measure(track, rng))
    return out


def open_sky() -> SceneRaycaster:
    ground = trimesh.creation.box(extents=(200.0, 200.0, 0.1))
    ground.apply_translation((0.0, 0.0, -0.05))
    return SceneRaycaster(mesh_scene((ground, GeomCategory.GROUND)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_open_sky_gives_rtk_fixes_with_the_configured_sigma(seed: int) -> None:
    cfg = GnssConfig()
    gnss = Gnss(cfg, CanopyConfig(), open_sky())
    antenna = (3.0, -2.0, 0.7)
    out = fixes(gnss, still(antenna), 60.0, seed)
    assert all(f.quality == FixQuality.RTK_FIXED for f in out)
    assert all(f.satellites_used == cfg.n_satellites for f in out)
    enu = np.array([fix_to_enu(f, cfg) for f in out])
    error = enu - np.array(antenna)
    # No multipath and no wrong fixes under an open sky: white noise of 1.5 / 3 cm.
    assert error[:, :2].std(axis=0) == pytest.approx([0.015, 0.015], rel=0.15)
    assert error[:, 2].std() == pytest.approx(0.03, rel=0.15)
    assert np.abs(error.mean(axis=0)).max() < 0.006
    np.testing.assert_allclose(out[0].sigma_enu_m, [0.015, 0.015, 0.03])


def test_dense_canopy_lowers_the_fixed_fraction_and_raises_sigma() -> None:
    dense = OrchardConfig(
        n_rows=4,
        trees_per_row=16,
        tree={"height_m": 3.5},
        canopy={"clusters_per_m": 5.0, "cluster_radius_m": 0.4, "porosity": 0.15},
    )
    layout = generate_layout(dense, np.random.default_rng(0))
    cfg = GnssConfig()
    orchard = Gnss(cfg, dense.canopy, SceneRaycaster(static_mesh(layout)))
    sky = Gnss(cfg, dense.canopy, open_sky())
    lane = layout.lanes[1].points_xy_m
    fixed, sigma, blocked = [], [], []
    for seed, i in enumerate(np.linspace(10, len(lane) - 10, 5).astype(int)):
        antenna = (*lane[i], 0.7)
        out = fixes(orchard, still(antenna), 20.0, seed)
        fixed.append(np.mean([f.quality == FixQuality.RTK_FIXED for f in out]))
        sigma.append(np.mean([f.sigma_enu_m[0] for f in out if np.isfinite(f.sigma_enu_m[0])]))
        blocked.append(orchard.last_view.blocked_fraction)
        open_out = fixes(sky, still(antenna), 5.0, seed)
        assert all(f.quality == FixQuality.RTK_FIXED for f in open_out)
    # Half or more of the sky is behind the rows; RTK holds less than half the time there
    # and the reported SD is several times the open-sky 1.5 cm.
    assert np.mean(blocked) > 0.4
    assert np.mean(fixed) < 0.5
    assert np.mean(sigma) > 3 * 0.015


def test_losing_the_sky_loses_the_fix_and_regaining_it_takes_time() -> None:
    cfg = GnssConfig(time_to_fix_s=5.0)
    roof = trimesh.creation.box(extents=(60.0, 60.0, 0.1))
    roof.apply_translation((0.0, 0.0, 3.0))
    gnss = Gnss(cfg, CanopyConfig(), SceneRaycaster(mesh_scene((roof, GeomCategory.POST))))

    class Walk:
        stamp_s = 0.0

        def site_poses(self, name, times):
            x = 0.0 if 5.0 <= self.stamp_s < 10.0 else 100.0  # under the roof for 5 s
            return np.array([[x, 0.0, 1.0]]), np.eye(3)[None]

    out = fixes(gnss, Walk(), 25.0, 0)
    quality = np.array([f.quality for f in out])
    stamps = np.array([f.stamp_s for f in out])
    under = (stamps >= 5.0) & (stamps < 10.0)
    assert np.all(quality[under] == FixQuality.NONE)
    first_fixed_after = stamps[(stamps >= 10.0) & (quality == FixQuality.RTK_FIXED)][0]
    # Time to fix is drawn from 0.5-1.5 x 5 s.
    assert 10.0 + 2.5 - 0.11 <= first_fixed_after <= 10.0 + 7.5 + 0.11
    assert np.all(quality[stamps < 5.0] == FixQuality.RTK_FIXED)


def test_geodetic_conversions_are_exact_and_round_trip() -> None:
    # Known points of the WGS-84 ellipsoid.
    np.testing.assert_allclose(
        pymap3d.geodetic2ecef(0.0, 0.0, 0.0), [6378137.0, 0.0, 0.0], atol=1e-6
    )
    np.testing.assert_allclose(
        pymap3d.geodetic2ecef(90.0, 0.0, 0.0), [0.0, 0.0, 6356752.314245], atol=1e-5
    )
    cfg = GnssConfig()
    rng = np.random.default_rng(0)
    enu = rng.uniform(-500.0, 500.0, (100, 3))
    lat, lon, h = pymap3d.enu2geodetic(
        *enu.T, cfg.origin_latitude_deg, cfg.origin_longitude_deg, cfg.origin_height_m
    )
    back = np.column_stack(
        pymap3d.geodetic2enu(
            lat, lon, h, cfg.origin_latitude_deg, cfg.origin_longitude_deg, cfg.origin_height_m
        )
    )
    np.testing.assert_allclose(back, enu, atol=1e-6)
    # 1 m north is 1 / (meridian radius of curvature) radians of latitude.
    phi = np.radians(cfg.origin_latitude_deg)
    e2 = 6.69437999014e-3
    meridian = 6378137.0 * (1 - e2) / (1 - e2 * np.sin(phi) ** 2) ** 1.5
    lat1, _, _ = pymap3d.enu2geodetic(
        0.0, 1.0, 0.0, cfg.origin_latitude_deg, cfg.origin_longitude_deg, cfg.origin_height_m
    )
    expected = np.degrees(1.0 / (meridian + cfg.origin_height_m))
    assert lat1 - cfg.origin_latitude_deg == pytest.approx(expected, rel=1e-6)
