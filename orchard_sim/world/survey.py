"""Survey files: an orchard's trees, trellis posts and tag brackets as a CSV table.

One row per surveyed object::

    kind,row,index,x_m,y_m,height_m,leader_left_deg,leader_right_deg
    tree,0,0,0.012,-0.031,3.08,29.1,31.4
    post,0,0,-1.5,0.0,,,
    bracket,0,0,1.5,0.0,,,

``kind`` is ``tree``, ``post`` or ``bracket``; ``row`` and ``index`` number the rows and the
objects along each row; ``x_m``, ``y_m`` are world ENU metres (east, north of the orchard
origin). The tree columns ``height_m`` and the leader angles (from the vertical) are optional:
an empty cell takes the scenario's mean. Every row needs at least two posts, which define the
row line the alleys are derived from. Ground heights come from the scenario's terrain.

Reading a survey is how a real orchard becomes the simulated one: export the layout, or
write the table from a field survey, and point ``orchard.survey_path`` at it.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from nav_stack.atomic_io import atomic_file
from nav_stack.messages import TagMap
from nav_stack.planning.vector_map import VectorMap
from orchard_sim.config import OrchardConfig, ScenarioError
from orchard_sim.world.layout import (
    OrchardLayout,
    PlantedOrchard,
    assemble_layout,
    make_lane,
    row_polylines,
)

COLUMNS = ("kind", "row", "index", "x_m", "y_m", "height_m", "leader_left_deg", "leader_right_deg")
KINDS = ("tree", "post", "bracket")

MAX_COORDINATE_M = 10_000.0
"""Survey positions are local ENU metres from the orchard's geodetic origin; one farther than
10 km is a survey in another frame (UTM eastings, degrees), not an orchard."""


class SurveyError(ScenarioError):
    """A survey file that cannot be used; the message is one line naming file, line, field."""


def export_survey(layout: OrchardLayout, path: str | Path) -> None:
    """Write the layout's planted positions as a survey CSV (atomically).

    Positions are written to the micrometre, so reading the file back rebuilds the same
    orchard.
    """
    planted = layout.planted
    path = Path(path)
    with atomic_file(path) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(COLUMNS)
        for i in range(len(planted.tree_row)):
            left, right = np.degrees(planted.tree_leader_angle_rad[i])
            writer.writerow(
                [
                    "tree",
                    int(planted.tree_row[i]),
                    int(planted.tree_index[i]),
                    f"{planted.tree_xy_m[i, 0]:.6f}",
                    f"{planted.tree_xy_m[i, 1]:.6f}",
                    f"{planted.tree_height_m[i]:.6f}",
                    f"{left:.6f}",
                    f"{right:.6f}",
                ]
            )
        for kind, rows, indices, xys in (
            ("post", planted.post_row, planted.post_index, planted.post_xy_m),
            ("bracket", planted.bracket_row, planted.bracket_index, planted.bracket_xy_m),
        ):
            for i in range(len(rows)):
                writer.writerow(
                    [
                        kind,
                        int(rows[i]),
                        int(indices[i]),
                        f"{xys[i, 0]:.6f}",
                        f"{xys[i, 1]:.6f}",
                        "",
                        "",
                        "",
                    ]
                )


def _number(path: Path, line: int, field: str, text: str, *, integer: bool = False) -> float:
    try:
        value = int(text) if integer else float(text)
    except (TypeError, ValueError):  # TypeError: the row has no such column (None)
        kind = "an integer" if integer else "a number"
        raise SurveyError(f"{path}:{line}: {field} = {text!r}: must be {kind}") from None
    if not integer and not math.isfinite(value):
        raise SurveyError(f"{path}:{line}: {field} = {text!r}: must be finite")
    if field in ("x_m", "y_m") and abs(value) > MAX_COORDINATE_M:
        raise SurveyError(
            f"{path}:{line}: {field} = {text!r}: more than {MAX_COORDINATE_M:.0f} m from the "
            "origin (positions are local ENU metres, not UTM or degrees)"
        )
    if integer and value < 0:
        raise SurveyError(f"{path}:{line}: {field} = {text!r}: must be >= 0")
    return value


def read_survey(path: str | Path, cfg: OrchardConfig) -> PlantedOrchard:
    """Parse a survey CSV into planted positions.

    Args:
        path: The CSV file.
        cfg: The orchard section, for the defaults of optional tree columns.

    Returns:
        The planted orchard.

    Raises:
        SurveyError: Missing file or columns, text that is not UTF-8, a bad value, an id given
            twice, trunks or posts that overlap, fewer than two rows, or a row with fewer than
            two posts.
    """
    path = Path(path)
    try:
        content = path.read_text(encoding="utf-8")
    except OSError as error:
        raise SurveyError(f"{path}: cannot read the survey: {error.strerror}") from None
    except UnicodeDecodeError as error:
        raise SurveyError(f"{path}: the survey is not UTF-8 text (byte {error.start})") from None
    trees: list[tuple[int, int, float, float, float, float, float]] = []
    objects: dict[str, list[tuple[int, int, float, float]]] = {"post": [], "bracket": []}
    lines: dict[str, list[int]] = {"tree": [], "post": [], "bracket": []}
    first_seen: dict[tuple[str, int, int], int] = {}
    y_angle = cfg.trellis.y_angle_deg
    reader = csv.DictReader(io.StringIO(content, newline=""))
    missing = [c for c in COLUMNS[:5] if c not in (reader.fieldnames or [])]
    if missing:
        raise SurveyError(f"{path}:1: missing column(s) {', '.join(missing)}")
    for line, record in enumerate(reader, start=2):
        kind = (record.get("kind") or "").strip()
        if kind not in KINDS:
            raise SurveyError(f"{path}:{line}: kind = {kind!r}: must be one of {KINDS}")
        row = int(_number(path, line, "row", record["row"], integer=True))
        index = int(_number(path, line, "index", record["index"], integer=True))
        x = _number(path, line, "x_m", record["x_m"])
        y = _number(path, line, "y_m", record["y_m"])
        earlier = first_seen.setdefault((kind, row, index), line)
        if earlier != line:
            raise SurveyError(
                f"{path}:{line}: {kind} {row},{index}: also on line {earlier} (each kind, "
                "row and index once)"
            )
        lines[kind].append(line)
        if kind != "tree":
            objects[kind].append((row, index, x, y))
            continue

        def optional(field: str, default: float, line: int = line, rec: dict = record) -> float:
            text = (rec.get(field) or "").strip()
            return default if text == "" else _number(path, line, field, text)

        height = optional("height_m", cfg.tree.height_m)
        if height <= cfg.trellis.fork_height_m:
            raise SurveyError(
                f"{path}:{line}: height_m = {height}: must exceed the fork height "
                f"{cfg.trellis.fork_height_m} m"
            )
        trees.append(
            (
                row,
                index,
                x,
                y,
                height,
                optional("leader_left_deg", y_angle),
                optional("leader_right_deg", y_angle),
            )
        )
    posts = objects["post"]
    rows = sorted({p[0] for p in posts})
    for row in sorted({t[0] for t in trees} | set(rows)):
        if sum(p[0] == row for p in posts) < 2:
            raise SurveyError(f"{path}: row {row} has fewer than two posts; its line is unknown")
    if len(rows) < 2:
        raise SurveyError(
            f"{path}: posts in {len(rows)} row(s): an orchard needs at least two rows (an alley)"
        )
    _check_overlaps(path, cfg, trees, posts, lines)
    tree_table = np.array(trees, dtype=float).reshape(-1, 7)
    post_table = np.array(posts, dtype=float).reshape(-1, 4)
    bracket_table = np.array(objects["bracket"], dtype=float).reshape(-1, 4)
    return PlantedOrchard(
        tree_row=tree_table[:, 0].astype(int),
        tree_index=tree_table[:, 1].astype(int),
        tree_xy_m=tree_table[:, 2:4],
        tree_height_m=tree_table[:, 4],
        tree_leader_angle_rad=np.radians(tree_table[:, 5:7]),
        post_row=post_table[:, 0].astype(int),
        post_index=post_table[:, 1].astype(int),
        post_xy_m=post_table[:, 2:4],
        bracket_row=bracket_table[:, 0].astype(int),
        bracket_index=bracket_table[:, 1].astype(int),
        bracket_xy_m=bracket_table[:, 2:4],
    )


def _check_overlaps(
    path: Path,
    cfg: OrchardConfig,
    trees: list[tuple[int, int, float, float, float, float, float]],
    posts: list[tuple[int, int, float, float]],
    lines: dict[str, list[int]],
) -> None:
    """Refuse two trunks, or two posts, closer than their radii allow (a point surveyed twice).

    A post next to a trunk is allowed: orchards set posts in the tree line, and the generator
    itself plants some within a trunk's radius of a post.
    """
    for kind, table, radius_m in (
        ("tree", trees, cfg.tree.trunk_radius_m),
        ("post", posts, cfg.trellis.post_radius_m),
    ):
        if len(table) < 2:
            continue
        xy = np.array([t[2:4] for t in table], dtype=float)
        pairs = cKDTree(xy).query_pairs(2.0 * radius_m, output_type="ndarray")
        if len(pairs):
            i, j = min(pairs.tolist(), key=lambda ij: (max(ij), min(ij)))
            gap = float(np.linalg.norm(xy[i] - xy[j]))
            first, second = sorted((lines[kind][i], lines[kind][j]))
            raise SurveyError(
                f"{path}:{second}: this {kind} and the {kind} on line {first} coincide "
                f"({gap:.3f} m apart; their radii need {2.0 * radius_m:.3f} m)"
            )


def layout_from_survey(
    cfg: OrchardConfig, path: str | Path, rng: np.random.Generator
) -> OrchardLayout:
    """Build an orchard from a survey file.

    Args:
        cfg: The orchard section (tree shapes, canopy, trellis, tags, terrain).
        path: The survey CSV.
        rng: Random generator; consumed the same way as :func:`generate_layout` so that an
            exported survey read back with the same seed gives the same orchard.

    Returns:
        The layout.
    """
    planted = read_survey(path, cfg)
    _, assemble_rng = rng.spawn(2)
    return assemble_layout(cfg, planted, assemble_rng)


def surveyed_tag_map(layout: OrchardLayout, rng: np.random.Generator) -> TagMap:
    """The tag map a surveyor hands the robot: true poses plus survey error, never the truth.

    Each tag's centre is off by ``tags.survey_error_m`` (SD per axis); its facing is the row's
    direction as surveyed, with the same error turned into an angle over the plate's width.

    Args:
        layout: The orchard.
        rng: The survey's random generator (the nav stream of the run).
    """
    tags = layout.tags
    error = layout.config.tags.survey_error_m
    centre = tags.centre_xyz_m + error * rng.standard_normal(tags.centre_xyz_m.shape)
    yaw = np.arctan2(tags.normal_xy[:, 1], tags.normal_xy[:, 0])
    yaw = yaw + (error / max(tags.size_m, 1e-9)) * rng.standard_normal(len(yaw))
    return TagMap(
        tags.family,
        tags.size_m,
        tags.tag_id.copy(),
        centre,
        np.column_stack([np.cos(yaw), np.sin(yaw)]),
    )


def surveyed_vector_map(
    layout: OrchardLayout, error_m: float, rng: np.random.Generator
) -> VectorMap:
    """The vector map a surveyor hands the robot: lanes between the *surveyed* post lines.

    Each post's position is off by ``error_m`` (SD per axis, as an RTK survey pole gives);
    the alleys' centre-lines are derived from those positions exactly as the orchard derives
    its true lanes, so the map carries the survey's error and never the truth. Heights are
    the terrain under each point (a survey measures them too).

    Args:
        layout: The orchard.
        error_m: Survey error SD per axis.
        rng: The survey's random generator.
    """
    planted = layout.planted
    noisy = dataclasses.replace(
        planted,
        post_xy_m=planted.post_xy_m + error_m * rng.standard_normal(planted.post_xy_m.shape),
    )
    lines = row_polylines(noisy)
    rows = sorted(lines)
    lanes = [make_lane(i, lines[rows[i]], lines[rows[i + 1]]) for i in range(len(rows) - 1)]
    centrelines = [
        np.column_stack([lane.points_xy_m, layout.terrain.height_at(lane.points_xy_m)])
        for lane in lanes
    ]
    half_widths = []
    for i, lane in enumerate(lanes):
        d_left = np.min(np.linalg.norm(lines[rows[i]][:, None] - lane.points_xy_m[None], axis=2))
        d_right = np.min(
            np.linalg.norm(lines[rows[i + 1]][:, None] - lane.points_xy_m[None], axis=2)
        )
        half_widths.append(float(min(d_left, d_right)))
    return VectorMap.from_alleys(centrelines, [lane.curvature_per_m for lane in lanes], half_widths)
