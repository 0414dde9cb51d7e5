"""The NDT mapper's incremental map is the same, to the bit, as thinning and building from all."""

from __future__ import annotations

import numpy as np
import pytest

from nav_stack.localization.ndt import NdtMap, voxel_downsample, voxel_keys
from nav_stack.mapping.incremental_map import SLAB_CELLS, IncrementalNdtMap

MAP_VOXEL_M = 0.1
NDT_VOXEL_M = 1.0


def _orchard_like_sweep(rng: np.random.Generator, x_m: float) -> np.ndarray:
    """Posts, trunks and leaf clusters within 15 m of ``x_m``, and ground: a sweep's points."""
    centres = np.column_stack(
        [
            rng.uniform(x_m - 15, x_m + 15, 60),
            rng.choice([-3.0, 3.0, 9.0], 60),
            rng.uniform(0, 3, 60),
        ]
    )
    clusters = np.repeat(centres, 40, axis=0) + rng.normal(0, 0.25, (2400, 3))
    ground = np.column_stack(
        [
            rng.uniform(x_m - 15, x_m + 15, 1500),
            rng.uniform(-6, 12, 1500),
            rng.normal(0, 0.02, 1500),
        ]
    )
    return np.vstack([clusters, ground])


def _assert_same(incremental: IncrementalNdtMap, cloud: np.ndarray) -> None:
    reference = NdtMap.from_points(cloud, NDT_VOXEL_M)
    assert incremental.points_m.tobytes() == cloud.tobytes()
    for name in ("keys", "mean_m", "info", "count"):
        got, want = getattr(incremental.ndt_map, name), getattr(reference, name)
        assert got.shape == want.shape and got.tobytes() == want.tobytes(), name


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_drive_of_updates_matches_thinning_everything_each_time(seed: int) -> None:
    # A drive along x and back: sweeps overlap what is mapped, reach new slabs and old ones.
    rng = np.random.default_rng(seed)
    incremental = IncrementalNdtMap(MAP_VOXEL_M, NDT_VOXEL_M)
    cloud = np.zeros((0, 3))
    for x_m in [*np.arange(0.0, 40.0, 2.5), *np.arange(40.0, -5.0, -7.5)]:
        new = np.vstack([_orchard_like_sweep(rng, x_m) for _ in range(3)])
        incremental.add(new)
        cloud = voxel_downsample(np.vstack([cloud, new]), MAP_VOXEL_M)
        _assert_same(incremental, cloud)
    assert incremental.full_updates == 1  # only the first: no centroid left its voxel
    assert len(incremental) == len(cloud) > 20_000
    span_x = np.ptp(cloud[:, 0]) / MAP_VOXEL_M
    assert span_x > 10 * SLAB_CELLS  # the updates ran over many slabs


def test_a_centroid_rounded_out_of_its_voxel_falls_back_to_thinning_everything() -> None:
    # Five copies of the largest double in the voxel below 0.9 m: their mean rounds to 0.9,
    # the next voxel's face. Thinning everything moves it there; so must the update.
    x_m = 0.8999999999999999
    assert np.floor(x_m / MAP_VOXEL_M) == 8 and np.floor(0.9 / MAP_VOXEL_M) == 9
    rng = np.random.default_rng(3)
    first = _orchard_like_sweep(rng, 0.0)
    incremental = IncrementalNdtMap(MAP_VOXEL_M, NDT_VOXEL_M)
    incremental.add(first)
    cloud = voxel_downsample(first, MAP_VOXEL_M)
    stack = np.tile([x_m, 20.05, 1.05], (5, 1))
    assert (
        voxel_keys(voxel_downsample(stack, MAP_VOXEL_M), MAP_VOXEL_M)[0]
        != (voxel_keys(stack[:1], MAP_VOXEL_M)[0])
    )
    for new in (stack, _orchard_like_sweep(rng, 1.0), np.array([[0.9, 20.05, 1.05]])):
        incremental.add(new)
        cloud = voxel_downsample(np.vstack([cloud, new]), MAP_VOXEL_M)
        _assert_same(incremental, cloud)
    assert incremental.full_updates >= 2


def test_empty_updates_change_nothing() -> None:
    incremental = IncrementalNdtMap(MAP_VOXEL_M, NDT_VOXEL_M)
    incremental.add(np.zeros((0, 3)))
    assert len(incremental) == 0 and len(incremental.ndt_map) == 0
    points = _orchard_like_sweep(np.random.default_rng(4), 0.0)
    incremental.add(points)
    before = incremental.points_m
    incremental.add(np.zeros((0, 3)))
    assert incremental.points_m.tobytes() == before.tobytes()
    _assert_same(incremental, voxel_downsample(points, MAP_VOXEL_M))
