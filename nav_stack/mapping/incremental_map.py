"""The NDT mapper's map, updated where new sweeps land instead of rebuilt from the whole cloud.

The map is a cloud thinned to one point per ``map_voxel_m`` voxel (the centroid of what fell in
it) and the NDT voxels (``ndt_voxel_m`` Gaussians, :class:`NdtMap`) built from that cloud. The
mapper adds the sweeps of every metre driven. Thinning everything again and rebuilding every
NDT voxel costs time in proportion to the map, so a drive's mapping cost grew with the square
of its length (one rebuild at 1.6 million map points: 0.9 s, against a metre driven every
second). :class:`IncrementalNdtMap` recomputes only the thin voxels the new points fall in and
the NDT voxels that hold a thin point that changed. Every other voxel keeps its value, and the
result is the same, to the bit, as thinning and building from everything:

- Thinning (:func:`voxel_downsample` of the cloud followed by the new points) groups the points
  by voxel key and sums each group in input order. A voxel no new point falls in holds one
  point of the cloud, its earlier centroid, and a one-point mean is the point itself (no
  stored point is ``-0.0``: each is a sum started from ``0.0``). A voxel new points fall in
  sums its cloud point first and then the new points in their order, as the update does.
  That holds while every centroid lies in the voxel it is the mean of. A mean of nearly equal
  values can round past all of them, onto a neighbouring voxel's face; the update checks
  every centroid it makes, and when one has left its voxel it thins everything instead (and
  keeps doing so while such a point is in the cloud).
- NDT voxels (:meth:`NdtMap.from_points`) sum each voxel's points in cloud order
  (:func:`~nav_stack.localization.ndt_kernel.group_moments`), and each voxel's Gaussian is
  computed from its own sums alone. The cloud points of an untouched voxel, and their order,
  do not change.

The cloud is kept in slabs across x (:data:`SLAB_CELLS` thin voxels wide), each in key order:
a key orders x first, so the slabs one after another are the cloud in key order, and an update
copies only the slabs its points fall in (a sweep reaches 30 m; a 20 ha block's map is 500 m
long).
"""

from __future__ import annotations

import numpy as np

from nav_stack.localization.ndt import NdtMap, voxel_inverse, voxel_keys
from nav_stack.localization.ndt_kernel import KEY_BASE, group_means

SLAB_CELLS = 32
"""Thin voxels across x in one slab of the cloud (3.2 m at the mapper's 0.1 m)."""


def _members(keys: np.ndarray, sorted_set: np.ndarray) -> np.ndarray:
    """Whether each of ``keys`` is in ``sorted_set`` (ascending, distinct, not empty)."""
    at = np.minimum(np.searchsorted(sorted_set, keys), len(sorted_set) - 1)
    return sorted_set[at] == keys


def _x_index(keys: np.ndarray) -> np.ndarray:
    """The (shifted) x voxel index a key holds: keys order by it first."""
    return keys // (KEY_BASE * KEY_BASE)


class _Slab:
    """The cloud's points in one slab across x, in key order, with their keys."""

    def __init__(self, points_m: np.ndarray, keys: np.ndarray, ndt_keys: np.ndarray) -> None:
        self.points_m = points_m
        self.keys = keys  # each point's own thin-voxel key
        self.ndt_keys = ndt_keys  # each point's NDT voxel key
        ndt_x = _x_index(ndt_keys)
        self.ndt_x_range = (int(ndt_x.min()), int(ndt_x.max())) if len(ndt_x) else (0, -1)


class IncrementalNdtMap:
    """A thinned point cloud and its NDT voxels, extended by :meth:`add`.

    Args:
        map_voxel_m: The cloud keeps one point per voxel of this edge.
        ndt_voxel_m: Edge of the NDT voxels.
        min_points: NDT voxels with fewer cloud points are left out.
    """

    def __init__(self, map_voxel_m: float, ndt_voxel_m: float, min_points: int = 6) -> None:
        self.map_voxel_m = map_voxel_m
        self.ndt_voxel_m = ndt_voxel_m
        self.min_points = min_points
        self.ndt_map = NdtMap.from_points(np.zeros((0, 3)), ndt_voxel_m, min_points)
        """The NDT voxels of :attr:`points_m`."""
        self.full_updates = 0
        """Updates that thinned and built everything (the first, and after a point left its
        voxel)."""
        self._slabs: dict[int, _Slab] = {}
        self._in_own_voxels = True  # each point lies in the voxel it is the mean of

    @property
    def points_m(self) -> np.ndarray:
        """(M, 3) the thinned cloud, in the order of its voxel keys (a new array)."""
        return self._joined()[0]

    def __len__(self) -> int:
        return sum(len(slab.keys) for slab in self._slabs.values())

    def _joined(self) -> tuple[np.ndarray, np.ndarray]:
        slabs = [self._slabs[i] for i in sorted(self._slabs)]
        if not slabs:
            return np.zeros((0, 3)), np.zeros(0, np.int64)
        return (
            np.concatenate([slab.points_m for slab in slabs]),
            np.concatenate([slab.keys for slab in slabs]),
        )

    def add(self, new_points_m: np.ndarray) -> None:
        """Thin the cloud followed by ``new_points_m`` (N, 3) and update the NDT voxels."""
        new = np.ascontiguousarray(new_points_m, dtype=float).reshape(-1, 3)
        if not self._slabs or not self._in_own_voxels:
            self._build_all(new)
            return
        if len(new) == 0:
            return
        touched, new_group = voxel_inverse(new, self.map_voxel_m)
        slab_of = _x_index(touched) // SLAB_CELLS
        ids, first = np.unique(slab_of, return_index=True)
        runs = list(zip(ids.tolist(), np.append(first[1:], len(touched)).tolist(), strict=True))
        # The cloud points in touched voxels, slab by slab: in cloud order.
        old_points, old_group, old_at = [], [], []
        start = 0
        for slab_id, stop in runs:
            slab = self._slabs.get(slab_id)
            if slab is not None and len(slab.keys):
                keys = touched[start:stop]
                at = np.minimum(np.searchsorted(slab.keys, keys), len(slab.keys) - 1)
                had = slab.keys[at] == keys
                old_points.append(slab.points_m[at[had]])
                old_group.append(start + np.flatnonzero(had))
                old_at.append(at[had])
            else:
                old_at.append(np.zeros(0, np.intp))
            start = stop
        centroids = group_means(
            np.concatenate([*old_points, new]),
            np.concatenate([*old_group, new_group]),
            len(touched),
        )
        if not np.array_equal(voxel_keys(centroids, self.map_voxel_m), touched):
            self._build_all(new)
            return
        centroid_ndt_keys = voxel_keys(centroids, self.ndt_voxel_m)
        changed = [centroid_ndt_keys]
        start = 0
        for (slab_id, stop), old in zip(runs, old_at, strict=True):
            part = slice(start, stop)
            slab = self._slabs.get(slab_id)
            if slab is None:
                self._slabs[slab_id] = _Slab(
                    centroids[part], touched[part], centroid_ndt_keys[part]
                )
            else:
                changed.append(slab.ndt_keys[old])
                kept = np.ones(len(slab.keys), bool)
                kept[old] = False
                kept_keys = slab.keys[kept]
                place = np.searchsorted(kept_keys, touched[part])
                self._slabs[slab_id] = _Slab(
                    np.insert(slab.points_m[kept], place, centroids[part], axis=0),
                    np.insert(kept_keys, place, touched[part]),
                    np.insert(slab.ndt_keys[kept], place, centroid_ndt_keys[part]),
                )
            start = stop
        self._update_ndt(np.unique(np.concatenate(changed)))

    def _build_all(self, new: np.ndarray) -> None:
        """Thin the cloud and the new points together and build every NDT voxel."""
        cloud = np.concatenate([self.points_m, new])
        if len(cloud) == 0:
            return
        self.full_updates += 1
        groups, inverse = voxel_inverse(cloud, self.map_voxel_m)
        points = group_means(cloud, inverse, len(groups))
        keys = voxel_keys(points, self.map_voxel_m)
        self._in_own_voxels = bool(np.array_equal(keys, groups))
        ndt_keys = voxel_keys(points, self.ndt_voxel_m)
        # By the group's key: the points in key order, whatever their own keys are.
        slab_of = _x_index(groups) // SLAB_CELLS
        ids, first = np.unique(slab_of, return_index=True)
        bounds = np.append(first, len(groups))
        self._slabs = {
            int(i): _Slab(points[a:b], keys[a:b], ndt_keys[a:b])
            for i, a, b in zip(ids, bounds[:-1], bounds[1:], strict=True)
        }
        self.ndt_map = NdtMap.from_points(points, self.ndt_voxel_m, self.min_points)

    def _update_ndt(self, changed: np.ndarray) -> None:
        """Rebuild the NDT voxels with keys in ``changed`` (sorted) from their cloud points."""
        changed_x = _x_index(changed)
        reached = [
            slab
            for _, slab in sorted(self._slabs.items())
            if np.any((changed_x >= slab.ndt_x_range[0]) & (changed_x <= slab.ndt_x_range[1]))
        ]
        points = np.concatenate(
            [np.zeros((0, 3))] + [s.points_m[_members(s.ndt_keys, changed)] for s in reached]
        )
        part = NdtMap.from_points(points, self.ndt_voxel_m, self.min_points)
        old = self.ndt_map
        stay = ~_members(old.keys, changed) if len(old) else np.zeros(0, bool)
        place = np.searchsorted(old.keys[stay], part.keys)
        self.ndt_map = NdtMap(
            self.ndt_voxel_m,
            np.insert(old.keys[stay], place, part.keys),
            np.insert(old.mean_m[stay], place, part.mean_m, axis=0),
            np.insert(old.info[stay], place, part.info, axis=0),
            np.insert(old.count[stay], place, part.count),
        )
