"""What keeps a 20 ha block buildable gives the results of the plain computation, to the bit.

The indexed Embree mesh, the chunked face normals, the sway of only the clusters in range:
each is checked against the computation it replaced.
"""

from __future__ import annotations

import numpy as np
import pytest

from orchard_sim.config import OrchardConfig, WindConfig
from orchard_sim.sensors.embree_scene import EmbreeTriangles
from orchard_sim.sensors.raycast import SceneRaycaster, face_normals_f32
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.mesh import static_mesh
from orchard_sim.world.wind import CanopySway


@pytest.fixture(scope="module")
def mesh():
    layout = generate_layout(
        OrchardConfig(n_rows=4, trees_per_row=30, tags={"enabled": False}),
        np.random.default_rng(3),
    )
    return static_mesh(layout)


def _rays(mesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = mesh.mesh.bounds
    origins = (lo + (hi - lo) * rng.random((n, 3))).astype(np.float32)
    origins[:, 2] = rng.uniform(0.2, 2.5, n)
    dirs = rng.standard_normal((n, 3)).astype(np.float32)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return np.ascontiguousarray(origins), np.ascontiguousarray(dirs)


@pytest.mark.parametrize("seed", [0, 1])
def test_an_indexed_scene_hits_what_the_triangle_soup_hits(mesh, seed: int) -> None:
    vertices, faces = mesh.mesh.vertices, mesh.mesh.faces
    soup = EmbreeTriangles(vertices.astype(np.float32)[faces], threads=1)
    indexed = EmbreeTriangles(vertices, faces, threads=1)
    origins, dirs = _rays(mesh, 200_000, seed)
    far = np.full(len(origins), 60.0, np.float32)
    t_soup, f_soup = soup.first_hits(origins, dirs, far)
    t_idx, f_idx = indexed.first_hits(origins, dirs, far)
    assert 0.2 < np.mean(f_soup >= 0) < 0.9
    np.testing.assert_array_equal(f_idx, f_soup)
    np.testing.assert_array_equal(t_idx, t_soup)


def test_chunked_face_normals_are_trimeshs(mesh, monkeypatch) -> None:
    import orchard_sim.sensors.raycast as raycast

    monkeypatch.setattr(raycast, "NORMALS_CHUNK", 4096)  # many chunks, a ragged last one
    normals = face_normals_f32(mesh.mesh.vertices, mesh.mesh.faces)
    assert len(mesh.mesh.faces) % 4096 != 0
    np.testing.assert_array_equal(normals, mesh.mesh.face_normals.astype(np.float32))


@pytest.mark.parametrize("time_s", [0.0, 3.7, 61.25])
def test_the_sway_of_all_or_some_clusters_is_the_sway_of_each(time_s: float) -> None:
    sway = CanopySway(WindConfig())
    n = 50_000
    each = sway.displacement_m(np.arange(n), time_s)
    assert np.abs(each).max() > 0.01
    np.testing.assert_array_equal(sway.displacement_of_all_m(n, time_s), each)
    only = np.random.default_rng(0).choice(n, 7_000, replace=False)
    some = sway.displacement_of_all_m(n, time_s, only)
    np.testing.assert_array_equal(some[only], each[only])
    rest = np.setdiff1d(np.arange(n), only)
    assert not some[rest].any()


def test_rays_enter_only_the_clusters_within_reach(mesh) -> None:
    caster = SceneRaycaster(mesh, threads=1)
    max_range_m = 25.0  # shorter than the 90 m rows: most clusters are out of reach
    rng = np.random.default_rng(5)
    origins = np.tile([[2.0, 3.0, 0.8]], (20_000, 1)) + rng.normal(0, 0.05, (20_000, 3))
    dirs = rng.standard_normal((20_000, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) * 0.3
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    hits = caster.cast(origins, dirs, max_range_m, porosity=0.0)
    faces = hits.face[hits.hit]
    canopy = np.unique(
        caster.face_primitive[faces[caster.face_category[faces] == GeomCategory.CANOPY]]
    )
    reach = caster.clusters_within_reach(origins, max_range_m)
    assert len(canopy) > 50
    assert set(canopy.tolist()) <= set(reach.tolist())
    assert len(reach) < 0.5 * np.sum(mesh.primitives.category == GeomCategory.CANOPY)
