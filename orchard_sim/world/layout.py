"""Procedural Y-trellis pear orchard as pure data.

:func:`generate_layout` draws an orchard from its config and a random generator; the survey
module builds one from measured tree and post positions. Both hand the *planted* positions to
:func:`assemble_layout`, which derives everything else (ground heights, headings, wires, tags,
lanes, headlands, canopy) the same way, so an orchard exported as a survey and read back is the
same orchard.

Frames: world ENU, metres. Rows run along ``row_heading_deg``; row ``r`` lies at lateral
offset ``r * row_spacing_m`` to the left of row 0; alley ``a`` is the lane between rows ``a``
and ``a + 1``. Tree 0 of row 0 stands at the world origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from nav_stack.geometry import polyline_arc_length, project_on_polyline
from orchard_sim.config import OrchardConfig
from orchard_sim.world.terrain import Terrain, generate_terrain

LANE_SAMPLE_SPACING_M = 0.5
"""Spacing of the points of a lane centre-line."""

END_TOLERANCE_M = 0.01
"""How far past the end of one row a point of the other still counts as beside it."""

CURVATURE_WINDOW_M = 10.0
"""Length over which lane heading and curvature are smoothed (longer than a post bay)."""


@dataclass(frozen=True, eq=False)
class PlantedOrchard:
    """What a survey records: where each tree, post and tag bracket stands (x, y in metres).

    Trees also carry their height and the angles of their two leaders from the vertical
    (left, right of the row direction), which a survey may or may not measure.
    """

    tree_row: np.ndarray
    tree_index: np.ndarray
    tree_xy_m: np.ndarray
    tree_height_m: np.ndarray
    tree_leader_angle_rad: np.ndarray
    post_row: np.ndarray
    post_index: np.ndarray
    post_xy_m: np.ndarray
    bracket_row: np.ndarray
    bracket_index: np.ndarray
    bracket_xy_m: np.ndarray


@dataclass(frozen=True, eq=False)
class Wires:
    """Straight wire spans between consecutive posts of a row."""

    row: np.ndarray
    height_m: np.ndarray
    start_xyz_m: np.ndarray
    end_xyz_m: np.ndarray


@dataclass(frozen=True, eq=False)
class Tags:
    """AprilTags on the brackets: one facing each alley, back to back."""

    tag_id: np.ndarray
    bracket: np.ndarray
    centre_xyz_m: np.ndarray
    normal_xy: np.ndarray
    size_m: float
    family: str


@dataclass(frozen=True, eq=False)
class Lane:
    """Centre-line of an alley, sampled every ~0.5 m from its first to its last row post.

    Attributes:
        alley: Alley index (between rows ``alley`` and ``alley + 1``).
        points_xy_m: (N, 2) points along the lane.
        heading_rad: (N,) direction of travel from the first point to the last.
        curvature_per_m: (N,) signed curvature (left turns positive).
        arc_length_m: (N,) distance along the lane from its first point.
    """

    alley: int
    points_xy_m: np.ndarray
    heading_rad: np.ndarray
    curvature_per_m: np.ndarray
    arc_length_m: np.ndarray


@dataclass(frozen=True, eq=False)
class Headland:
    """Open ground beyond one end of the rows, as a polygon (4, 2) in world x, y."""

    end: str
    polygon_xy_m: np.ndarray


@dataclass(frozen=True, eq=False)
class Canopy:
    """Leaf clusters as ellipsoids: centre, semi-axes (along row, across, up), tree, yaw."""

    tree: np.ndarray
    centre_xyz_m: np.ndarray
    radii_m: np.ndarray
    yaw_rad: np.ndarray


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A static obstacle (:mod:`orchard_sim.world.obstacles`).

    Attributes:
        kind: What it is (``bin``, ``branch``, ... :data:`orchard_sim.config.OBSTACLE_KINDS`).
        shape: ``box`` (size = full length, width, height; length along ``yaw_rad``) or
            ``cylinder`` (standing; size = diameter, -, height).
        centre_xyz_m: Centre of the shape, world ENU.
        size_m: (3,) see ``shape``.
        yaw_rad: Heading of the box's length.
    """

    kind: str
    shape: str
    centre_xyz_m: np.ndarray
    size_m: np.ndarray
    yaw_rad: float


@dataclass(frozen=True, eq=False)
class OrchardLayout:
    """Everything that stands in the orchard, as plain arrays.

    Per-tree arrays are indexed by tree number; ``tree_base_xyz_m`` is where the trunk meets
    the ground. Post arrays likewise. ``row_heading_rad`` at a tree or post is the local
    direction of its row.
    """

    config: OrchardConfig
    planted: PlantedOrchard
    terrain: Terrain
    tree_base_xyz_m: np.ndarray
    tree_row_heading_rad: np.ndarray
    post_base_xyz_m: np.ndarray
    post_row_heading_rad: np.ndarray
    bracket_base_xyz_m: np.ndarray
    bracket_row_heading_rad: np.ndarray
    wires: Wires
    tags: Tags
    canopy: Canopy
    lanes: tuple[Lane, ...]
    headlands: tuple[Headland, ...]
    obstacles: tuple[Obstacle, ...]
    bounds_xy_m: np.ndarray = field(repr=False)

    @property
    def n_rows(self) -> int:
        """Number of tree rows."""
        return len(np.unique(self.planted.post_row))

    @property
    def n_trees(self) -> int:
        """Number of standing trees."""
        return len(self.planted.tree_row)


# ---------------------------------------------------------------------------------------------
# Row geometry: a reference arc of constant curvature, rows at lateral offsets from it.
# ---------------------------------------------------------------------------------------------


def _row_point(
    cfg: OrchardConfig, row: int, s_along_m: np.ndarray, lateral_m: float = 0.0
) -> np.ndarray:
    """World x, y of a point on row ``row`` at arc length ``s_along_m`` along that row.

    The reference curve starts at the origin heading along the rows with curvature
    ``row_curvature_per_m``; row ``row`` is offset to its left by ``row * row_spacing_m`` and
    its points are spaced by arc length along the row itself.
    """
    kappa = cfg.row_curvature_per_m
    offset = row * cfg.row_spacing_m + lateral_m
    s = np.asarray(s_along_m, dtype=float)
    if kappa == 0.0:
        u, v = s, np.full_like(s, offset)
    else:
        s_ref = s / (1.0 - kappa * offset)
        theta = kappa * s_ref
        u = np.sin(theta) / kappa - offset * np.sin(theta)
        v = (1.0 - np.cos(theta)) / kappa + offset * np.cos(theta)
    heading = np.radians(cfg.row_heading_deg)
    c, sn = np.cos(heading), np.sin(heading)
    return np.stack([c * u - sn * v, sn * u + c * v], axis=-1)


def _row_frame(cfg: OrchardConfig, row: int, s_along_m: np.ndarray) -> np.ndarray:
    """Direction of row ``row`` (world yaw, radians) at arc length ``s_along_m``."""
    offset = row * cfg.row_spacing_m
    s = np.asarray(s_along_m, dtype=float)
    return np.radians(cfg.row_heading_deg) + cfg.row_curvature_per_m * s / (
        1.0 - cfg.row_curvature_per_m * offset
    )


def _post_stations_m(cfg: OrchardConfig) -> np.ndarray:
    """Arc lengths of the posts along a row: anchor posts half a tree gap beyond the ends."""
    length = (cfg.trees_per_row - 1) * cfg.tree_spacing_m
    start, end = -0.5 * cfg.tree_spacing_m, length + 0.5 * cfg.tree_spacing_m
    n_bays = max(1, int(np.ceil((end - start) / cfg.trellis.post_spacing_m - 1e-9)))
    return np.linspace(start, end, n_bays + 1)


def _bracket_stations_m(cfg: OrchardConfig) -> np.ndarray:
    """Arc lengths of the tag brackets: every ``tags.spacing_m``, kept clear of the trunks."""
    if not cfg.tags.enabled:
        return np.zeros(0)
    length = (cfg.trees_per_row - 1) * cfg.tree_spacing_m
    stations = 0.5 * cfg.tree_spacing_m + np.arange(0.0, length, cfg.tags.spacing_m)
    stations = stations[stations < length]
    # A bracket may not stand within 0.3 m of a trunk or a post.
    trunks = np.arange(cfg.trees_per_row) * cfg.tree_spacing_m
    obstacles = np.concatenate([trunks, _post_stations_m(cfg)])
    for i, s in enumerate(stations):
        nearest = obstacles[np.argmin(np.abs(obstacles - s))]
        if abs(nearest - s) < 0.3:
            stations[i] = nearest + 0.3 * (1.0 if s >= nearest else -1.0)
    return stations


def generate_layout(cfg: OrchardConfig, rng: np.random.Generator) -> OrchardLayout:
    """Draw a Y-trellis orchard from its configuration.

    Args:
        cfg: The orchard section of the scenario.
        rng: Random generator; the same generator state gives the same orchard.

    Returns:
        The layout: trees, posts, wires, tag brackets, canopy, lanes, headlands, terrain.

    Example:
        >>> import numpy as np
        >>> from orchard_sim.config import OrchardConfig
        >>> layout = generate_layout(OrchardConfig(n_rows=3, trees_per_row=5),
        ...                          np.random.default_rng(0))
        >>> len(layout.lanes)
        2
    """
    planting_rng, assemble_rng = rng.spawn(2)
    rows, indices, xys, heights, leaders = [], [], [], [], []
    y_angle = np.radians(cfg.trellis.y_angle_deg)
    for row in range(cfg.n_rows):
        s = np.arange(cfg.trees_per_row) * cfg.tree_spacing_m
        nominal = _row_point(cfg, row, s)
        jitter = planting_rng.normal(0.0, cfg.position_jitter_m, size=nominal.shape)
        present = planting_rng.random(cfg.trees_per_row) >= cfg.missing_tree_probability
        height = cfg.tree.height_m + planting_rng.normal(
            0.0, cfg.tree.height_sd_m, cfg.trees_per_row
        )
        leader = y_angle + planting_rng.normal(
            0.0, np.radians(cfg.tree.leader_angle_sd_deg), (cfg.trees_per_row, 2)
        )
        rows.append(np.full(present.sum(), row))
        indices.append(np.flatnonzero(present))
        xys.append((nominal + jitter)[present])
        heights.append(np.clip(height, cfg.trellis.fork_height_m + 0.5, None)[present])
        leaders.append(np.clip(leader, np.radians(2.0), np.radians(80.0))[present])

    post_s = _post_stations_m(cfg)
    bracket_s = _bracket_stations_m(cfg)
    planted = PlantedOrchard(
        tree_row=np.concatenate(rows),
        tree_index=np.concatenate(indices),
        tree_xy_m=np.concatenate(xys),
        tree_height_m=np.concatenate(heights),
        tree_leader_angle_rad=np.concatenate(leaders),
        post_row=np.repeat(np.arange(cfg.n_rows), len(post_s)),
        post_index=np.tile(np.arange(len(post_s)), cfg.n_rows),
        post_xy_m=np.concatenate([_row_point(cfg, r, post_s) for r in range(cfg.n_rows)]),
        bracket_row=np.repeat(np.arange(cfg.n_rows), len(bracket_s)),
        bracket_index=np.tile(np.arange(len(bracket_s)), cfg.n_rows),
        bracket_xy_m=np.concatenate(
            [_row_point(cfg, r, bracket_s) for r in range(cfg.n_rows)]
        ).reshape(-1, 2),
    )
    return assemble_layout(cfg, planted, assemble_rng)


# ---------------------------------------------------------------------------------------------
# Assembly: everything derived from the planted positions.
# ---------------------------------------------------------------------------------------------


def _resample(points: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points at the given fractions (0..1) of a polyline's length."""
    arc = polyline_arc_length(points)
    target = fractions * arc[-1]
    return np.stack([np.interp(target, arc, points[:, k]) for k in range(2)], axis=-1)


def row_polylines(planted: PlantedOrchard) -> dict[int, np.ndarray]:
    """Each row's line through its posts, ordered by post index."""
    lines = {}
    for row in np.unique(planted.post_row):
        mask = planted.post_row == row
        order = np.argsort(planted.post_index[mask])
        lines[int(row)] = planted.post_xy_m[mask][order]
    return lines


def _heading_along(line: np.ndarray, xy: np.ndarray, half_window_m: float = 1.0) -> np.ndarray:
    """Direction of a polyline at the projection of each query point.

    The direction is the chord from 1 m before to 1 m after the projection, so it is
    continuous along the line (a post standing on a vertex gets the bisector of its two
    spans, and does not flip between them under a micrometre's change).
    """
    arc = polyline_arc_length(line)
    s = project_on_polyline(xy, line).arc_length_m
    lo = np.clip(s - half_window_m, 0.0, arc[-1])
    hi = np.clip(s + half_window_m, 0.0, arc[-1])
    p_lo = np.column_stack([np.interp(lo, arc, line[:, k]) for k in range(2)])
    p_hi = np.column_stack([np.interp(hi, arc, line[:, k]) for k in range(2)])
    d = p_hi - p_lo
    return np.arctan2(d[:, 1], d[:, 0])


def _closest_on_polyline(points: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point of a polyline to each query point, and whether it lies past an end."""
    projection = project_on_polyline(points, line)
    nearest, t_near = projection.segment, projection.fraction
    # Beyond an end by more than 1 cm; the tolerance keeps rows whose ends line up (the usual
    # case) from flipping in and out under micrometre changes, e.g. a survey round trip.
    seg_length = np.linalg.norm(line[nearest + 1] - line[nearest], axis=1)
    past_end = ((nearest == 0) & (t_near * seg_length < -END_TOLERANCE_M)) | (
        (nearest == len(line) - 2) & ((t_near - 1.0) * seg_length > END_TOLERANCE_M)
    )
    return projection.closest_xy_m, past_end


def quadratic_smooth(
    values: np.ndarray, window: int, deriv: int = 0, delta: float = 1.0
) -> np.ndarray:
    """Savitzky-Golay smoothing with a quadratic, as scipy's ``savgol_filter`` does it.

    The same numbers as ``scipy.signal.savgol_filter(values, window, 2, deriv, delta,
    mode="interp")`` (a test holds the two together): each sample is the value (or the first
    derivative, ``deriv=1``, per ``delta`` of sample spacing) at the centre of the
    least-squares quadratic through the ``window`` samples around it; the first and last
    ``window // 2`` take the quadratic through the first or last window, evaluated where they
    are. Here rather than scipy's for its import: scipy.signal costs 0.7 s of every run's
    start-up for this one call.
    """
    if deriv not in (0, 1) or window % 2 == 0 or window < 3 or len(values) < window:
        raise ValueError(f"window {window}, deriv {deriv}, {len(values)} values: not smoothable")
    half = window // 2
    offsets = np.arange(-half, half + 1, dtype=float)
    weights = np.linalg.pinv(np.vander(offsets, 3, increasing=True))[deriv]
    out = np.empty(len(values))
    out[half : len(values) - half] = sliding_window_view(values, window) @ weights / delta**deriv
    where = np.arange(window, dtype=float)
    n = len(values)
    for first, positions in ((0, where[:half]), (n - window, where[window - half :])):
        fit = np.polynomial.polynomial.polyfit(where, values[first : first + window], 2)
        if deriv:
            fit = np.polynomial.polynomial.polyder(fit)
        out[first + positions.astype(int)] = (
            np.polynomial.polynomial.polyval(positions, fit) / delta**deriv
        )
    return out


def make_lane(alley: int, left: np.ndarray, right: np.ndarray) -> Lane:
    """Centre-line between two rows' post lines, sampled every ~0.5 m.

    Each point of the finer of the two lines is paired with the closest point of the other;
    their midpoints, where both rows are present, form the lane. Rows of different lengths
    (curved rows planted at equal spacing along each row) give a lane over their overlap.
    """
    mids = []
    for line, other in ((left, right), (right, left)):
        length = polyline_arc_length(line)[-1]
        samples = _resample(line, np.linspace(0.0, 1.0, int(np.ceil(length / 0.25)) + 1))
        closest, past_end = _closest_on_polyline(samples, other)
        mids.append(0.5 * (samples + closest)[~past_end])
    # Both passes give the same curve; order the union along the lane and thin it out.
    forward = left[-1] - left[0]
    forward /= np.linalg.norm(forward)
    union = np.concatenate(mids)
    union = union[np.argsort(union @ forward)]
    length = polyline_arc_length(union)[-1]
    n = max(3, int(np.ceil(length / LANE_SAMPLE_SPACING_M)) + 1)
    points = _resample(union, np.linspace(0.0, 1.0, n))
    arc = polyline_arc_length(points)
    d = np.gradient(points, arc, axis=0)
    raw_heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    # Row lines are chords between posts, so heading is smoothed (and curvature taken as its
    # derivative) over a window of one post bay or more: a quadratic Savitzky-Golay fit.
    step = arc[-1] / (n - 1)
    window = min(n if n % 2 else n - 1, 2 * int(np.ceil(CURVATURE_WINDOW_M / step / 2)) + 1)
    if window >= 5:
        heading = quadratic_smooth(raw_heading, window)
        curvature = quadratic_smooth(raw_heading, window, deriv=1, delta=step)
    else:
        heading, curvature = raw_heading, np.gradient(raw_heading, arc)
    return Lane(alley, points, heading, curvature, arc)


def _grow_canopy(
    cfg: OrchardConfig,
    base_xyz: np.ndarray,
    heading: np.ndarray,
    height: np.ndarray,
    leader_angle: np.ndarray,
    rng: np.random.Generator,
) -> Canopy:
    """Leaf clusters along each leader from the canopy start height to the leader tip."""
    canopy = cfg.canopy
    trees, centres, radii, yaws = [], [], [], []
    fork = cfg.tree.trunk_height_m
    for tree in range(len(base_xyz)):
        along = np.array([np.cos(heading[tree]), np.sin(heading[tree])])
        left = np.array([-along[1], along[0]])
        for side, sign in enumerate((1.0, -1.0)):
            angle = leader_angle[tree, side]
            leader_length = (height[tree] - fork) / np.cos(angle)
            start = max(0.0, (canopy.start_height_m - fork) / np.cos(angle))
            n = max(1, round(canopy.clusters_per_m * (leader_length - start)))
            t = start + (leader_length - start) * (np.arange(n) + rng.random(n)) / n
            lateral = sign * np.sin(angle) * t + rng.normal(0.0, 0.1, n)
            up = fork + np.cos(angle) * t + rng.normal(0.0, 0.05, n)
            spread = rng.uniform(-0.45, 0.45, n) * cfg.tree_spacing_m
            xy = base_xyz[tree, :2] + spread[:, None] * along + lateral[:, None] * left
            r = np.clip(
                rng.normal(canopy.cluster_radius_m, canopy.cluster_radius_sd_m, n),
                0.3 * canopy.cluster_radius_m,
                None,
            )
            trees.append(np.full(n, tree))
            centres.append(np.column_stack([xy, base_xyz[tree, 2] + up]))
            # Pear hedges are wider along the row than across it.
            radii.append(np.column_stack([1.4 * r, r, 0.9 * r]))
            yaws.append(np.full(n, heading[tree]))
    return Canopy(
        tree=np.concatenate(trees),
        centre_xyz_m=np.concatenate(centres),
        radii_m=np.concatenate(radii),
        yaw_rad=np.concatenate(yaws),
    )


def lane_point(lane: Lane, along_m: float, offset_m: float) -> tuple[np.ndarray, float]:
    """World x, y and heading at a distance along a lane, offset to its left."""
    along = float(np.clip(along_m, 0.0, lane.arc_length_m[-1]))
    x = np.interp(along, lane.arc_length_m, lane.points_xy_m[:, 0])
    y = np.interp(along, lane.arc_length_m, lane.points_xy_m[:, 1])
    heading = float(np.interp(along, lane.arc_length_m, lane.heading_rad))
    left = np.array([-np.sin(heading), np.cos(heading)])
    return np.array([x, y]) + offset_m * left, heading


def assemble_layout(
    cfg: OrchardConfig, planted: PlantedOrchard, rng: np.random.Generator
) -> OrchardLayout:
    """Derive the whole orchard from the planted positions.

    Args:
        cfg: The orchard section (shapes of trees, trellis, canopy, tags, terrain).
        planted: Where trees, posts and tag brackets stand.
        rng: Random generator for the terrain roughness and the canopy.

    Returns:
        The complete layout.
    """
    terrain_rng, canopy_rng = rng.spawn(2)
    lines = row_polylines(planted)
    row_ids = sorted(lines)
    if len(row_ids) < 2:
        raise ValueError("an orchard needs at least two rows of posts")

    # Ground covering the rows and the headlands, with a margin.
    reach = cfg.headland_width_m + 2.0
    extended = []
    for line in lines.values():
        for tip, inner in ((0, 1), (-1, -2)):
            outward = line[tip] - line[inner]
            extended.append(line[tip] + reach * outward / np.linalg.norm(outward))
    all_xy = np.concatenate([planted.tree_xy_m, planted.post_xy_m, np.array(extended)])
    bounds = np.array([all_xy.min(axis=0) - 2.0, all_xy.max(axis=0) + 2.0])
    terrain = generate_terrain(cfg.terrain, bounds, np.radians(cfg.row_heading_deg), terrain_rng)

    def on_ground(xy: np.ndarray) -> np.ndarray:
        return np.column_stack([xy, terrain.height_at(xy)]) if len(xy) else np.zeros((0, 3))

    def headings(rows: np.ndarray, xy: np.ndarray) -> np.ndarray:
        out = np.zeros(len(xy))
        for row in np.unique(rows):
            mask = rows == row
            out[mask] = _heading_along(lines[int(row)], xy[mask])
        return out

    tree_base = on_ground(planted.tree_xy_m)
    tree_heading = headings(planted.tree_row, planted.tree_xy_m)
    post_base = on_ground(planted.post_xy_m)
    post_heading = headings(planted.post_row, planted.post_xy_m)
    bracket_base = on_ground(planted.bracket_xy_m)
    bracket_heading = headings(planted.bracket_row, planted.bracket_xy_m)

    # Wires: on each arm at each height, straight between consecutive posts of a row.
    trellis = cfg.trellis
    tan_y = np.tan(np.radians(trellis.y_angle_deg))
    wire_row, wire_h, wire_a, wire_b = [], [], [], []
    for row in row_ids:
        mask = np.flatnonzero(planted.post_row == row)
        mask = mask[np.argsort(planted.post_index[mask])]
        base, heading = post_base[mask], post_heading[mask]
        left = np.column_stack([-np.sin(heading), np.cos(heading)])
        for height in trellis.wire_heights_m:
            for sign in (1.0, -1.0):
                offset = sign * (height - trellis.fork_height_m) * tan_y
                pts = np.column_stack([base[:, :2] + offset * left, base[:, 2] + height])
                wire_row.append(np.full(len(pts) - 1, row))
                wire_h.append(np.full(len(pts) - 1, height))
                wire_a.append(pts[:-1])
                wire_b.append(pts[1:])
    wires = Wires(
        row=np.concatenate(wire_row),
        height_m=np.concatenate(wire_h),
        start_xyz_m=np.concatenate(wire_a),
        end_xyz_m=np.concatenate(wire_b),
    )

    # Tags: two per bracket, back to back, each facing an alley; ids numbered in order.
    tag_cfg = cfg.tags
    n_brackets = len(bracket_base)
    normals = np.column_stack([-np.sin(bracket_heading), np.cos(bracket_heading)])
    stand_off = 0.03
    tag_normal = np.empty((2 * n_brackets, 2))
    tag_normal[0::2], tag_normal[1::2] = normals, -normals
    tag_bracket = np.repeat(np.arange(n_brackets), 2)
    tag_centre = np.column_stack(
        [
            bracket_base[tag_bracket, :2] + stand_off * tag_normal,
            bracket_base[tag_bracket, 2] + tag_cfg.height_m,
        ]
    ).reshape(-1, 3)
    tags = Tags(
        tag_id=np.arange(2 * n_brackets),
        bracket=tag_bracket,
        centre_xyz_m=tag_centre,
        normal_xy=tag_normal,
        size_m=tag_cfg.size_m,
        family=tag_cfg.family,
    )

    lanes = tuple(
        make_lane(i, lines[row_ids[i]], lines[row_ids[i + 1]]) for i in range(len(row_ids) - 1)
    )

    headlands = []
    first_line, last_line = lines[row_ids[0]], lines[row_ids[-1]]
    for end, tip, inner in (("start", 0, 1), ("end", -1, -2)):
        corners = []
        for line in (first_line, last_line):
            outward = line[tip] - line[inner]
            corners.append((line[tip], outward / np.linalg.norm(outward)))
        (a, out_a), (b, out_b) = corners
        width = cfg.headland_width_m
        headlands.append(Headland(end, np.array([a, b, b + width * out_b, a + width * out_a])))

    canopy = _grow_canopy(
        cfg,
        tree_base,
        tree_heading,
        planted.tree_height_m,
        planted.tree_leader_angle_rad,
        canopy_rng,
    )
    return OrchardLayout(
        config=cfg,
        planted=planted,
        terrain=terrain,
        tree_base_xyz_m=tree_base,
        tree_row_heading_rad=tree_heading,
        post_base_xyz_m=post_base,
        post_row_heading_rad=post_heading,
        bracket_base_xyz_m=bracket_base,
        bracket_row_heading_rad=bracket_heading,
        wires=wires,
        tags=tags,
        canopy=canopy,
        lanes=lanes,
        headlands=tuple(headlands),
        obstacles=(),
        bounds_xy_m=bounds,
    )
