"""Obstacles from the LiDAR: points that are neither ground nor trellis, clustered and tracked.

The detector works on one scan and the robot's estimated pose:

1. The points go to base_link with the LiDAR's calibrated extrinsics; those within
   ``max_range_m`` and not more than :data:`BEHIND_M` behind the robot are kept (it never
   reverses).
2. Ground is fitted locally: a plane through a low point (the 25th percentile) of each
   ``ground_cell_m`` cell of the alley floor around the robot (points off the trellis band),
   and each cell's own low point where it is near the plane (:func:`ground_height`), so
   slopes, a tilted robot and a rough alley do not raise false alarms; only points
   ``min_height_m`` to ``max_height_m`` above it count. The band starts above the grass (8 cm
   on the mapping day, 13 cm two weeks later) and ends below the lowest leaves (the default
   orchard's lowest clusters hang to 0.6 m, the ICP study's closed canopy to 0.5 m; the Scout
   with its LiDAR is 0.5 m tall). Measured over obstacle-free drives with the sweep's own
   pitch on rough ground: 0.15 m still let one ground patch a run through 6-8 m ahead in the
   ICP orchard, 0.18 m none (3 seeds).
3. The trellis comes from the vector map: points within ``row_clearance_m`` of a row line
   (each alley's centre-line ± its free width) are trunks, posts and leaders, and clusters
   beyond a row line (seen between the trunks) are in another alley: only the open space the
   robot is in (its alley, or the headland) is looked at.
4. What remains (map frame) is binned on a ``cell_m`` grid; 8-connected cells form a cluster
   (``scipy.ndimage.label``); clusters of fewer than ``min_points`` points are dropped.

:class:`ObstacleTracker` associates clusters with tracks scan to scan (nearest predicted
track within a gate) and estimates each track's velocity with an alpha-beta filter; a track
is reported once it was seen in ``confirm_scans`` (3) scans and is dropped ``coast_s`` after
it was last seen.

The sweep is not deskewed: at 1 m/s the robot moves 10 cm during a sweep, which the
obstacle clearance absorbs; the pose is taken back from the estimate's stamp to the sweep's
middle with the estimated velocity. What the body's pitch and roll do within a sweep on rough
ground is what limits the band's floor (above).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from nav_stack.geometry import polyline_arc_length, quat_to_matrix
from nav_stack.mapping.trellis import row_lines
from nav_stack.messages import LidarScan, ObstacleTrack, PoseEstimate
from nav_stack.params import require_positive
from nav_stack.planning.vector_map import VectorMap

ROW_SAMPLE_M = 0.05
"""Row lines are sampled this densely when they are rasterised."""

ROW_GRID_M = 0.1
"""Cell of the distance-to-row field (its look-ups are within a cell of the true distance)."""

ROW_DISTANCE_CAP_M = 2.5
"""Distances to the rows beyond this are reported as this."""

BEHIND_M = 1.0
"""Points farther behind base_link than this are not looked at (the robot never reverses;
the rear half of a sweep, fired 50 ms from the front, carries the most of the body's pitch
on rough ground)."""

OUTLINE_CELL_M = 0.1
"""A cluster's (and a track's) points are kept one per cell of this size."""

OUTLINE_SCANS = 10
"""A standing track's outline is the union of its clusters' points over this many scans."""

GROUND_ROW_DISTANCE_M = 0.8
"""The ground is fitted to the alley floor: points at least this far from a row line."""

GROUND_OUTLIER_M = 0.08
"""A cell's lowest point this far off the plane is left out of its fit."""

GROUND_PERCENTILE = 25.0
"""A floor cell's ground sample is its point at this percentile of height."""

GROUND_BUMP_M = 0.12
"""A cell's lowest point within this of the plane is the ground there (farther: an obstacle's)."""


def _cell_keys(xy_m: np.ndarray, cell_m: float) -> np.ndarray:
    """One int64 per ``cell_m`` grid cell of each point."""
    cells = np.floor(xy_m / cell_m).astype(np.int64) + (1 << 20)
    return cells[:, 0] * (1 << 21) + cells[:, 1]


def ground_height(points_m: np.ndarray, floor: np.ndarray, cell_m: float) -> np.ndarray | None:
    """Height of the alley floor under each point (base_link), or None without a floor.

    A plane ``z = a x + b y + c`` is fitted by least squares to one sample per ``cell_m``
    cell of the ``floor`` points (its point at :data:`GROUND_PERCENTILE` of height) near a
    first level guess (a low percentile of
    them: canopy-only cells over the alley are far above it), twice more with the cells
    within a tighter band (at last :data:`GROUND_OUTLIER_M`), so slopes and a tilted robot are
    followed. Under a point whose cell has a floor sample within :data:`GROUND_BUMP_M` of the
    plane, the ground is that sample (bumps and grass of a rough alley); elsewhere the plane.
    """
    if int(np.count_nonzero(floor)) < 3:
        return None
    # Cells as a small dense grid over the scan (column by column: NumPy is slow over an
    # (N, 3) array's short rows), so a cell's sample is found by one index per point.
    cx = np.floor(points_m[:, 0] * (1.0 / cell_m)).astype(np.int64)
    cy = np.floor(points_m[:, 1] * (1.0 / cell_m)).astype(np.int64)
    cx -= cx.min()
    cy -= cy.min()
    n_y = int(cy.max()) + 1
    cell = cx * n_y + cy
    idx = np.flatnonzero(floor)
    keys, z = cell[idx], points_m[idx, 2]
    # Sorted by cell, then height within it: one argsort of the cell with the height in
    # millimetres in the low bits (2.5x faster than a lexsort of the two).
    height_mm = np.clip(np.round(z * 1000.0).astype(np.int64) + (1 << 19), 0, (1 << 20) - 1)
    order = np.argsort((keys << 20) | height_mm)
    keys, idx = keys[order], idx[order]
    starts = np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]]))
    counts = np.diff(np.append(starts, len(keys)))
    # Each cell's sample: its point at the GROUND_PERCENTILE of z (sorted within the cell),
    # not its lowest, which range noise and grass penetration pull below the ground.
    pick = idx[starts + np.floor(GROUND_PERCENTILE / 100.0 * (counts - 1)).astype(np.int64)]
    lowest, lowest_key = points_m[pick], keys[starts]
    coef = np.array([0.0, 0.0, float(np.percentile(lowest[:, 2], 25))])
    for tolerance in (0.25, 2.0 * GROUND_OUTLIER_M, GROUND_OUTLIER_M):
        residual = lowest[:, 2] - (coef[0] * lowest[:, 0] + coef[1] * lowest[:, 1] + coef[2])
        use = np.abs(residual) <= tolerance
        if use.sum() < 3:
            return None
        design = np.column_stack([lowest[use, 0], lowest[use, 1], np.ones(use.sum())])
        coef = np.linalg.lstsq(design, lowest[use, 2], rcond=None)[0]
    plane = coef[0] * points_m[:, 0] + coef[1] * points_m[:, 1] + coef[2]
    residual = lowest[:, 2] - (coef[0] * lowest[:, 0] + coef[1] * lowest[:, 1] + coef[2])
    bump = np.abs(residual) <= GROUND_BUMP_M
    if not bump.any():
        return plane
    sample = np.full(int(cell.max()) + 1, np.nan)
    sample[lowest_key[bump]] = lowest[bump, 2]
    under = sample[cell]
    return np.where(np.isnan(under), plane, under)


@dataclass(frozen=True, eq=False)
class ObstacleCluster:
    """Points of one scan that stand together off the ground and off the trellis (map frame).

    Attributes:
        stamp_s: Middle of the sweep.
        centre_xy_m: (2,) mean of the points.
        radius_m: Horizontal distance from the centre to the farthest point.
        top_m: Height of the highest point above the ground.
        n_points: Points in the cluster.
        points_xy_m: (M, 2) its points, one per ``OUTLINE_CELL_M`` cell.
    """

    stamp_s: float
    centre_xy_m: np.ndarray
    radius_m: float
    top_m: float
    n_points: int
    points_xy_m: np.ndarray


def thinned(points_xy_m: np.ndarray) -> np.ndarray:
    """One point per :data:`OUTLINE_CELL_M` cell (the first in each)."""
    _, first = np.unique(_cell_keys(points_xy_m, OUTLINE_CELL_M), return_index=True)
    return points_xy_m[np.sort(first)]


class RowLines:
    """Distance from map points to the nearest tree row of a vector map.

    A distance field on a :data:`ROW_GRID_M` grid over the rows and a margin around them
    (``scipy.ndimage.distance_transform_edt`` from the rasterised row lines, built once), so a
    scan's look-up is one array index per point; distances are capped at
    :data:`ROW_DISTANCE_CAP_M` (all a detector asks is whether a point is near a row) and
    stored in centimetres, 16 MB for a 20 ha block.
    """

    def __init__(self, vector_map: VectorMap) -> None:
        samples = []
        for line in row_lines(vector_map):
            arc = polyline_arc_length(line)
            s = np.linspace(0.0, arc[-1], max(2, int(np.ceil(arc[-1] / ROW_SAMPLE_M)) + 1))
            samples.append(np.column_stack([np.interp(s, arc, line[:, k]) for k in range(2)]))
        self._field: np.ndarray | None = None
        if not samples:
            return
        points = np.concatenate(samples)
        margin = ROW_DISTANCE_CAP_M + ROW_GRID_M
        self._origin = points.min(axis=0) - margin
        shape = np.ceil((points.max(axis=0) + margin - self._origin) / ROW_GRID_M).astype(int) + 1
        cells = np.floor((points - self._origin) / ROW_GRID_M).astype(int)
        free = np.ones(shape, dtype=bool)
        free[cells[:, 0], cells[:, 1]] = False
        distance = ndimage.distance_transform_edt(free) * ROW_GRID_M
        self._field = np.round(np.minimum(distance, ROW_DISTANCE_CAP_M) * 100.0).astype(np.uint8)

    def distance_m(self, xy_m: np.ndarray) -> np.ndarray:
        """(N,) distance of each point to the nearest row line, at most the cap."""
        xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
        if self._field is None:
            return np.full(len(xy), ROW_DISTANCE_CAP_M)
        # Column by column (NumPy is slow over an (N, 2) array's short rows). Truncation
        # puts points up to a cell outside the low edges into the edge cells: those hold the
        # cap (the margin), as every point outside does.
        n_x, n_y = self._field.shape
        cx = ((xy[:, 0] - self._origin[0]) * (1.0 / ROW_GRID_M)).astype(np.int64)
        cy = ((xy[:, 1] - self._origin[1]) * (1.0 / ROW_GRID_M)).astype(np.int64)
        inside = (cx >= 0) & (cx < n_x) & (cy >= 0) & (cy < n_y)
        flat = np.take(self._field.ravel(), cx * n_y + cy, mode="clip")
        return np.where(inside, flat * 0.01, ROW_DISTANCE_CAP_M)

    def crosses(self, from_xy_m: np.ndarray, to_xy_m: np.ndarray) -> np.ndarray:
        """(N,) whether segments cross a row line (pass within a cell of one).

        The segments run from ``from_xy_m`` (2,) to each of ``to_xy_m`` (N, 2).
        """
        to = np.asarray(to_xy_m, dtype=float).reshape(-1, 2)
        if self._field is None or len(to) == 0:
            return np.zeros(len(to), dtype=bool)
        length = np.linalg.norm(to - from_xy_m, axis=1)
        steps = max(2, int(np.ceil(float(length.max(initial=0.0)) / (0.5 * ROW_GRID_M))) + 1)
        t = np.linspace(0.0, 1.0, steps)
        samples = from_xy_m + t[None, :, None] * (to - from_xy_m)[:, None, :]
        near = self.distance_m(samples.reshape(-1, 2)).reshape(len(to), steps) <= ROW_GRID_M
        return np.asarray(near.any(axis=1), dtype=bool)


class LidarObstacleDetector:
    """Clusters of a scan's points that are neither ground nor trellis (module docstring).

    Args:
        rows: The tree rows (from the vector map).
        min_height_m: Lowest height above the local ground that counts.
        max_height_m: Highest (below the canopy).
        row_clearance_m: Points this close to a row line are trellis.
        max_range_m: Points farther from the robot are not looked at.
        cell_m: Clustering grid.
        min_points: Smallest cluster.
        ground_cell_m: Cell of the local ground planes.
    """

    def __init__(
        self,
        rows: RowLines,
        min_height_m: float = 0.18,
        max_height_m: float = 0.4,
        row_clearance_m: float = 0.8,
        max_range_m: float = 15.0,
        cell_m: float = 0.25,
        min_points: int = 4,
        ground_cell_m: float = 1.0,
    ) -> None:
        require_positive(
            max_height_m=max_height_m,
            max_range_m=max_range_m,
            cell_m=cell_m,
            ground_cell_m=ground_cell_m,
        )
        if not 0.0 <= min_height_m < max_height_m:
            raise ValueError(f"min_height_m = {min_height_m}: must be in [0, max_height_m)")
        if min_points < 1:
            raise ValueError(f"min_points = {min_points}: must be >= 1")
        self.rows = rows
        self.min_height_m = min_height_m
        self.max_height_m = max_height_m
        self.row_clearance_m = row_clearance_m
        self.max_range_m = max_range_m
        self.cell_m = cell_m
        self.min_points = min_points
        self.ground_cell_m = ground_cell_m

    def detect(self, scan: LidarScan, estimate: PoseEstimate) -> list[ObstacleCluster]:
        """The obstacle clusters of ``scan`` seen from the estimated pose."""
        mid_s = scan.stamp_s + 0.5 * scan.sweep_duration_s
        ext = scan.extrinsics
        mount = quat_to_matrix(ext.quat_wxyz)
        # Near enough, and ahead or beside (the robot never reverses): one selection.
        forward_m = scan.points_m @ mount[0] + ext.translation_m[0]
        near = np.flatnonzero((scan.range_m <= self.max_range_m) & (forward_m >= -BEHIND_M))
        if len(near) == 0:
            return []
        base = scan.points_m[near] @ mount.T
        base += ext.translation_m
        # The pose at mid-sweep, taken back from the estimate's stamp with its velocity.
        position = estimate.position_m - estimate.linear_velocity_mps * (estimate.stamp_s - mid_s)
        world = base @ quat_to_matrix(estimate.quat_wxyz).T
        world += position
        row_distance = self.rows.distance_m(world[:, :2])
        ground = ground_height(base, row_distance > GROUND_ROW_DISTANCE_M, self.ground_cell_m)
        if ground is None:
            return []
        height = base[:, 2] - ground
        keep = (
            (height >= self.min_height_m)
            & (height <= self.max_height_m)
            & (row_distance > self.row_clearance_m)
        )
        world, height = world[keep], height[keep]
        if len(world) < self.min_points:
            return []
        cells = np.floor(world[:, :2] / self.cell_m).astype(np.int64)
        low = cells.min(axis=0)
        cells -= low
        grid = np.zeros(cells.max(axis=0) + 1, dtype=bool)
        grid[cells[:, 0], cells[:, 1]] = True
        labels, n_labels = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
        point_label = labels[cells[:, 0], cells[:, 1]] - 1
        counts = np.bincount(point_label, minlength=n_labels)
        out: list[ObstacleCluster] = []
        big = np.flatnonzero(counts >= self.min_points)
        if len(big) == 0:
            return out
        # Only the open space the robot is in: a cluster beyond a row line (seen between the
        # trunks) is another alley's. Clusters never straddle a row (its band is cut out).
        sums = np.column_stack(
            [np.bincount(point_label, world[:, k], minlength=n_labels) for k in range(2)]
        )
        centres = sums[big] / counts[big, None]
        big = big[~self.rows.crosses(position[:2], centres)]
        for k in big:
            members = point_label == k
            xy = world[members, :2]
            centre = xy.mean(axis=0)
            radius = float(np.max(np.linalg.norm(xy - centre, axis=1)))
            out.append(
                ObstacleCluster(
                    mid_s,
                    centre,
                    radius,
                    float(height[members].max()),
                    int(counts[k]),
                    thinned(xy),
                )
            )
        return out


@dataclass
class _Track:
    track_id: int
    position_m: np.ndarray
    velocity_mps: np.ndarray
    radius_m: float
    top_m: float
    last_s: float
    scans: int = 1
    n_points: int = 0
    outlines: list[np.ndarray] = field(default_factory=list)


class ObstacleTracker:
    """Tracks of obstacle clusters over scans, each with a velocity (module docstring).

    Args:
        gate_m: A cluster joins the nearest predicted track within this distance (plus the
            two radii's difference).
        alpha, beta: Gains of the alpha-beta filter on position and velocity.
        confirm_scans: Scans a track must be seen in before it is reported.
        coast_s: A track not seen for this long is dropped.
        max_speed_mps: Velocities are clipped to this (a walking person, a vehicle).
        standing_mps: Slower tracks are standing: their outline is the union of the points
            seen of them over the last scans (the faces seen from every side).
    """

    def __init__(
        self,
        gate_m: float = 1.0,
        alpha: float = 0.6,
        beta: float = 0.2,
        confirm_scans: int = 3,
        coast_s: float = 1.0,
        max_speed_mps: float = 3.0,
        standing_mps: float = 0.3,
    ) -> None:
        require_positive(gate_m=gate_m, coast_s=coast_s, max_speed_mps=max_speed_mps)
        self.standing_mps = standing_mps
        self.gate_m = gate_m
        self.alpha = alpha
        self.beta = beta
        self.confirm_scans = confirm_scans
        self.coast_s = coast_s
        self.max_speed_mps = max_speed_mps
        self._tracks: list[_Track] = []
        self._next_id = 1
        self._last_s: float | None = None

    def reset(self) -> None:
        """No tracks."""
        self._tracks = []
        self._next_id = 1
        self._last_s = None

    def update(self, stamp_s: float, clusters: list[ObstacleCluster]) -> tuple[ObstacleTrack, ...]:
        """Take one scan's clusters; the confirmed tracks after it."""
        if self._last_s is not None and stamp_s < self._last_s:
            return self.tracks(stamp_s)  # an older scan than one already taken: ignored
        self._last_s = stamp_s
        free = list(range(len(clusters)))
        # Nearest pairs first, each cluster and track used once.
        pairs = []
        for t_index, track in enumerate(self._tracks):
            predicted = track.position_m + track.velocity_mps * (stamp_s - track.last_s)
            for c_index in free:
                cluster = clusters[c_index]
                gap = float(np.linalg.norm(cluster.centre_xy_m - predicted))
                if gap <= self.gate_m + abs(cluster.radius_m - track.radius_m):
                    pairs.append((gap, t_index, c_index, predicted))
        used_tracks: set[int] = set()
        used_clusters: set[int] = set()
        for _gap, t_index, c_index, predicted in sorted(pairs, key=lambda p: p[0]):
            if t_index in used_tracks or c_index in used_clusters:
                continue
            used_tracks.add(t_index)
            used_clusters.add(c_index)
            track, cluster = self._tracks[t_index], clusters[c_index]
            dt = max(stamp_s - track.last_s, 1e-3)
            residual = cluster.centre_xy_m - predicted
            track.position_m = predicted + self.alpha * residual
            velocity = track.velocity_mps + self.beta * residual / dt
            speed = float(np.linalg.norm(velocity))
            if speed > self.max_speed_mps:
                velocity *= self.max_speed_mps / speed
            track.velocity_mps = velocity
            track.outlines = [*track.outlines, cluster.points_xy_m][-OUTLINE_SCANS:]
            track.radius_m = cluster.radius_m
            track.top_m = max(track.top_m, cluster.top_m)
            track.last_s = stamp_s
            track.scans += 1
            track.n_points = cluster.n_points
        for c_index in free:
            if c_index in used_clusters:
                continue
            cluster = clusters[c_index]
            self._tracks.append(
                _Track(
                    self._next_id,
                    cluster.centre_xy_m.copy(),
                    np.zeros(2),
                    cluster.radius_m,
                    cluster.top_m,
                    stamp_s,
                    n_points=cluster.n_points,
                    outlines=[cluster.points_xy_m],
                )
            )
            self._next_id += 1
        self._tracks = [t for t in self._tracks if stamp_s - t.last_s <= self.coast_s]
        return self.tracks(stamp_s)

    def tracks(self, stamp_s: float) -> tuple[ObstacleTrack, ...]:
        """The confirmed tracks, predicted to ``stamp_s``."""
        out = []
        for t in self._tracks:
            if t.scans < self.confirm_scans:
                continue
            shift = t.velocity_mps * (stamp_s - t.last_s)
            if float(np.linalg.norm(t.velocity_mps)) > self.standing_mps:
                outline = t.outlines[-1] + shift  # a moving one: as last seen, moved on
            else:
                outline = thinned(np.concatenate(t.outlines))  # a standing one: every face
            centre = t.position_m + shift
            out.append(
                ObstacleTrack(
                    track_id=t.track_id,
                    stamp_s=stamp_s,
                    position_m=centre,
                    velocity_mps=t.velocity_mps.copy(),
                    radius_m=float(np.max(np.linalg.norm(outline - centre, axis=1))),
                    top_m=t.top_m,
                    scans=t.scans,
                    last_seen_s=t.last_s,
                    outline_xy_m=outline,
                )
            )
        return tuple(out)
