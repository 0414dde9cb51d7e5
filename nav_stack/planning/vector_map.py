"""The vector map: the lanes the robot may drive, as the NDT study's hand-made map had them.

The form is Autoware's vector map (the one the study used), reduced to what an orchard needs:

- **point** ``pid, x_m, y_m, z_m``: a surveyed point, map frame (world ENU).
- **node** ``nid, pid``: a point that lanes start and end at.
- **lane** ``lnid, did, blid, flid, bnid, fnid, span_m, alley, kind``: a directed segment
  from node ``bnid`` to node ``fnid``. ``blid``/``flid`` are the lanes before and after it
  when there is exactly one (0 at a junction or an end); ``alley`` is the alley index
  (-1 on headland connections); ``kind`` is ``alley`` or ``uturn``.
- **dtlane** ``did, dist_m, pid, dir_rad, curvature_per_m, lw_m, rw_m``: the lane's geometry
  at its start: distance along its alley or connection, heading, signed curvature (left
  positive; Autoware stores a radius, which is infinite on a straight), and the free width to
  the left and right (half the row spacing on an alley).

Each alley is two chains of lanes over the same nodes, one per direction; each end of every
alley is joined to the same end of every other alley at most :data:`MAX_TURN_ALLEYS` away by
a U-turn connection. Lanes are joined
through shared nodes: the lanes after a lane are those that start at its ``fnid``, except its
own reverse. The four tables are saved as ``point.csv``, ``node.csv``, ``lane.csv`` and
``dtlane.csv`` in a folder, so a map can be hand-edited or imported from a survey tool.
"""

from __future__ import annotations

import csv
import heapq
import math
import os
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nav_stack.atomic_io import atomic_file
from nav_stack.geometry import polyline_arc_length
from nav_stack.planning import MAX_TURN_ALLEYS

MAX_TURN_RADIUS_M = 3.0
"""U-turns use half the distance between the alleys as radius, at most this."""

POINT_COLUMNS = ("pid", "x_m", "y_m", "z_m")
NODE_COLUMNS = ("nid", "pid")
LANE_COLUMNS = ("lnid", "did", "blid", "flid", "bnid", "fnid", "span_m", "alley", "kind")
DTLANE_COLUMNS = ("did", "dist_m", "pid", "dir_rad", "curvature_per_m", "lw_m", "rw_m")
LANE_KINDS = ("alley", "uturn")


class VectorMapError(ValueError):
    """A vector-map folder that cannot be used; the message names file, line and field."""


@dataclass(frozen=True, eq=False)
class VectorMap:
    """The four tables as arrays; ids are 1-based as in the CSV files, 0 means none.

    Attributes:
        point_xyz_m: (P, 3) points; point ``pid`` is row ``pid - 1``.
        node_pid: (N,) point of each node; node ``nid`` is row ``nid - 1``.
        lane_bnid, lane_fnid: (L,) start and end node of each lane (lane ``lnid`` is row
            ``lnid - 1``; its dtlane has the same index).
        lane_blid, lane_flid: (L,) the unique lane before / after, 0 if none or several.
        lane_alley: (L,) alley index, -1 on headland connections.
        lane_kind: (L,) ``alley`` or ``uturn``.
        dt_dist_m, dt_dir_rad, dt_curvature_per_m, dt_lw_m, dt_rw_m: (L,) dtlane fields.
    """

    point_xyz_m: np.ndarray
    node_pid: np.ndarray
    lane_bnid: np.ndarray
    lane_fnid: np.ndarray
    lane_blid: np.ndarray
    lane_flid: np.ndarray
    lane_alley: np.ndarray
    lane_kind: np.ndarray
    dt_dist_m: np.ndarray
    dt_dir_rad: np.ndarray
    dt_curvature_per_m: np.ndarray
    dt_lw_m: np.ndarray
    dt_rw_m: np.ndarray

    @property
    def n_lanes(self) -> int:
        """Number of lanes."""
        return len(self.lane_bnid)

    @property
    def n_alleys(self) -> int:
        """Number of alleys."""
        alleys = self.lane_alley[self.lane_alley >= 0]
        return int(alleys.max()) + 1 if len(alleys) else 0

    def node_xy(self, nid: np.ndarray | int) -> np.ndarray:
        """x, y of nodes by id."""
        return self.point_xyz_m[self.node_pid[np.asarray(nid) - 1] - 1, :2]

    def lane_span_m(self) -> np.ndarray:
        """(L,) length of each lane."""
        return np.linalg.norm(self.node_xy(self.lane_fnid) - self.node_xy(self.lane_bnid), axis=1)

    def successors(self, lane: int) -> list[int]:
        """Lanes (0-based indices) that may follow lane index ``lane``."""
        out = np.flatnonzero(
            (self.lane_bnid == self.lane_fnid[lane]) & (self.lane_fnid != self.lane_bnid[lane])
        )
        return [int(k) for k in out]

    def alley_lanes(self, alley: int, forward: bool) -> list[int]:
        """The chain of lanes (0-based) along an alley, in driving order.

        ``forward`` is the direction from the alley's first point to its last.
        """
        lanes = np.flatnonzero(self.lane_alley == alley)
        if not len(lanes):
            raise KeyError(f"the map has no alley {alley}")
        # The forward chain has increasing dist along the alley and starts at its first node.
        forward_heading = self.dt_dir_rad[lanes]
        ref = self.dt_dir_rad[lanes[np.argmin(self.dt_dist_m[lanes])]]
        same = np.cos(forward_heading - ref) > 0.0
        chain = lanes[same] if forward else lanes[~same]
        return [int(k) for k in chain[np.argsort(self.dt_dist_m[chain])]]

    def shortest_lanes(self, first: int, last: int) -> list[int]:
        """The cheapest chain of lanes from lane ``first`` to lane ``last`` (both included).

        Dijkstra over the lane graph, costs = lane lengths.

        Raises:
            ValueError: If ``last`` cannot be reached from ``first``.
        """
        span = self.lane_span_m()
        best = {first: 0.0}
        previous: dict[int, int] = {}
        heap = [(0.0, first)]
        while heap:
            cost, lane = heapq.heappop(heap)
            if lane == last:
                chain = [last]
                while chain[-1] != first:
                    chain.append(previous[chain[-1]])
                return chain[::-1]
            if cost > best[lane]:
                continue
            for nxt in self.successors(lane):
                c = cost + span[nxt]
                if c < best.get(nxt, math.inf):
                    best[nxt], previous[nxt] = c, lane
                    heapq.heappush(heap, (c, nxt))
        raise ValueError(f"lane {last + 1} cannot be reached from lane {first + 1}")

    def lane_polyline(self, lanes: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Points along a chain of consecutive lanes, and which of them lie on U-turns."""
        nodes = [self.lane_bnid[lanes[0]], *(self.lane_fnid[k] for k in lanes)]
        xy = self.node_xy(np.array(nodes))
        kinds = [self.lane_kind[k] for k in lanes]
        in_turn = np.array([kinds[0] == "uturn", *(k == "uturn" for k in kinds)])
        return xy, in_turn

    # -----------------------------------------------------------------------------------
    # Construction
    # -----------------------------------------------------------------------------------

    @classmethod
    def from_alleys(
        cls,
        centrelines_xyz_m: list[np.ndarray],
        curvature_per_m: list[np.ndarray],
        half_width_m: list[float],
    ) -> VectorMap:
        """Build the map of an orchard from its alleys' centre-lines.

        Args:
            centrelines_xyz_m: Per alley, (N, 3) points in driving order of the forward chain.
            curvature_per_m: Per alley, (N,) signed curvature along the forward direction.
            half_width_m: Per alley, the free half width (to the rows on either side).

        Returns:
            Alleys in both directions, and U-turns at both ends between every two alleys at
            most :data:`MAX_TURN_ALLEYS` apart.
        """
        builder = _Builder()
        ends: list[tuple[int, int]] = []  # (first node, last node) per alley
        for alley, (line, kappa, half) in enumerate(
            zip(centrelines_xyz_m, curvature_per_m, half_width_m, strict=True)
        ):
            nodes = [builder.node(p) for p in line]
            ends.append((nodes[0], nodes[-1]))
            heading = _headings(line[:, :2])
            arc = polyline_arc_length(line[:, :2])
            for k in range(len(nodes) - 1):
                builder.lane(
                    nodes[k], nodes[k + 1], arc[k], heading[k], kappa[k], half, half, alley
                )
            back_arc = arc[-1] - arc[::-1]
            for k in range(len(nodes) - 1, 0, -1):
                j = len(nodes) - 1 - k
                builder.lane(
                    nodes[k],
                    nodes[k - 1],
                    back_arc[j],
                    heading[k - 1] + np.pi,
                    -kappa[k],
                    half,
                    half,
                    alley,
                )
        # U-turns: from every alley's end to the same end of every other alley.
        for end in (0, 1):
            for a, line_a in enumerate(centrelines_xyz_m):
                tip, inner = (line_a[-1], line_a[-2]) if end else (line_a[0], line_a[1])
                arriving = tip[:2] - inner[:2]
                for b, line_b in enumerate(centrelines_xyz_m):
                    if a != b and abs(a - b) <= MAX_TURN_ALLEYS:
                        target = line_b[-1] if end else line_b[0]
                        builder.connection(ends[a][end], ends[b][end], tip, target, arriving)
        return builder.build()

    # -----------------------------------------------------------------------------------
    # CSV
    # -----------------------------------------------------------------------------------

    def save(self, folder: str | os.PathLike[str]) -> None:
        """Write ``point.csv``, ``node.csv``, ``lane.csv``, ``dtlane.csv`` into ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        n_lanes = self.n_lanes
        lane_ids = range(1, n_lanes + 1)

        def fixed(values: np.ndarray, digits: int) -> list[str]:
            return [f"{v:.{digits}f}" for v in values.tolist()]

        # Columns as Python lists first: formatting numpy scalars one by one took 27 s for a
        # 20 ha block's map (the same text).
        x, y, z = (fixed(self.point_xyz_m[:, i], 4) for i in range(3))
        tables: dict[str, tuple[tuple[str, ...], Iterable[tuple[object, ...]]]] = {
            "point.csv": (POINT_COLUMNS, zip(range(1, len(x) + 1), x, y, z, strict=True)),
            "node.csv": (
                NODE_COLUMNS,
                zip(range(1, len(self.node_pid) + 1), self.node_pid.tolist(), strict=True),
            ),
            "lane.csv": (
                LANE_COLUMNS,
                zip(
                    lane_ids,
                    lane_ids,
                    self.lane_blid.tolist(),
                    self.lane_flid.tolist(),
                    self.lane_bnid.tolist(),
                    self.lane_fnid.tolist(),
                    fixed(self.lane_span_m(), 4),
                    self.lane_alley.tolist(),
                    list(self.lane_kind),
                    strict=True,
                ),
            ),
            "dtlane.csv": (
                DTLANE_COLUMNS,
                zip(
                    lane_ids,
                    fixed(self.dt_dist_m, 4),
                    self.node_pid[self.lane_bnid - 1].tolist(),
                    fixed(self.dt_dir_rad, 6),
                    fixed(self.dt_curvature_per_m, 6),
                    fixed(self.dt_lw_m, 3),
                    fixed(self.dt_rw_m, 3),
                    strict=True,
                ),
            ),
        }
        for name, (columns, rows) in tables.items():
            with atomic_file(folder / name) as tmp, tmp.open("w", newline="") as handle:
                writer = csv.writer(handle)
                writer.writerow(columns)
                writer.writerows(rows)

    @classmethod
    def load(cls, folder: str | os.PathLike[str]) -> VectorMap:
        """Read a map saved by :meth:`save` (or written by hand in the same form).

        Raises:
            VectorMapError: Naming the file, line, field and value of the first problem.
        """
        folder = Path(folder)
        points = _read_table(folder / "point.csv", POINT_COLUMNS)
        nodes = _read_table(folder / "node.csv", NODE_COLUMNS)
        lanes = _read_table(folder / "lane.csv", LANE_COLUMNS)
        dtlanes = _read_table(folder / "dtlane.csv", DTLANE_COLUMNS)

        def ids(table: list[dict[str, str]], path: Path, key: str) -> None:
            for line, row in enumerate(table, start=2):
                if int(_num(path, line, key, row[key])) != line - 1:
                    raise VectorMapError(
                        f"{path}: line {line}: {key} = {row[key]!r}: ids must be 1, 2, 3, ... "
                        "in order"
                    )

        ids(points, folder / "point.csv", "pid")
        ids(nodes, folder / "node.csv", "nid")
        ids(lanes, folder / "lane.csv", "lnid")
        ids(dtlanes, folder / "dtlane.csv", "did")
        point_xyz = np.array(
            [
                [_num(folder / "point.csv", i, c, r[c]) for c in ("x_m", "y_m", "z_m")]
                for i, r in enumerate(points, start=2)
            ]
        ).reshape(-1, 3)

        def ref(path: Path, line: int, key: str, text: str, limit: int, zero: bool) -> int:
            value = int(_num(path, line, key, text))
            if not (0 if zero else 1) <= value <= limit:
                raise VectorMapError(
                    f"{path}: line {line}: {key} = {text!r}: no such id (1..{limit})"
                )
            return value

        node_pid = np.array(
            [
                ref(folder / "node.csv", i, "pid", r["pid"], len(points), False)
                for i, r in enumerate(nodes, start=2)
            ],
            dtype=np.int64,
        )
        lane_path = folder / "lane.csv"
        cols: dict[str, list[int]] = {k: [] for k in ("did", "blid", "flid", "bnid", "fnid")}
        alley, kind = [], []
        for i, r in enumerate(lanes, start=2):
            cols["did"].append(ref(lane_path, i, "did", r["did"], len(dtlanes), False))
            cols["blid"].append(ref(lane_path, i, "blid", r["blid"], len(lanes), True))
            cols["flid"].append(ref(lane_path, i, "flid", r["flid"], len(lanes), True))
            cols["bnid"].append(ref(lane_path, i, "bnid", r["bnid"], len(nodes), False))
            cols["fnid"].append(ref(lane_path, i, "fnid", r["fnid"], len(nodes), False))
            alley.append(int(_num(lane_path, i, "alley", r["alley"])))
            if r["kind"] not in LANE_KINDS:
                raise VectorMapError(
                    f"{lane_path}: line {i}: kind = {r['kind']!r}: must be one of {LANE_KINDS}"
                )
            kind.append(r["kind"])
        dt_path = folder / "dtlane.csv"
        did = np.array(cols["did"]) - 1

        def dt(key: str) -> np.ndarray:
            values = np.array(
                [_num(dt_path, i, key, r[key]) for i, r in enumerate(dtlanes, start=2)]
            )
            return values[did] if len(values) else values

        return cls(
            point_xyz_m=point_xyz,
            node_pid=node_pid,
            lane_bnid=np.array(cols["bnid"], dtype=np.int64),
            lane_fnid=np.array(cols["fnid"], dtype=np.int64),
            lane_blid=np.array(cols["blid"], dtype=np.int64),
            lane_flid=np.array(cols["flid"], dtype=np.int64),
            lane_alley=np.array(alley, dtype=np.int64),
            lane_kind=np.array(kind, dtype=object),
            dt_dist_m=dt("dist_m"),
            dt_dir_rad=dt("dir_rad"),
            dt_curvature_per_m=dt("curvature_per_m"),
            dt_lw_m=dt("lw_m"),
            dt_rw_m=dt("rw_m"),
        )


def u_turn_xy(end_xy: np.ndarray, heading_rad: float, target_xy: np.ndarray) -> np.ndarray:
    """A headland turn from the end of one alley into the start of another, driven back.

    Straight on until level with the farther of the two row ends, a quarter circle, a straight
    crossing if the alleys are more than two radii apart, a quarter circle, and straight back
    to ``target_xy``. The radius is half the lateral distance, at most
    :data:`MAX_TURN_RADIUS_M`. Points are about 0.3 m apart.
    """
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    to_local = np.array([[c, s], [-s, c]])
    dx, dy = to_local @ (target_xy - end_xy)
    side = 1.0 if dy >= 0 else -1.0
    lateral = abs(dy)
    radius = min(0.5 * lateral, MAX_TURN_RADIUS_M)
    x_turn = max(0.0, dx)
    n_arc = max(4, int(np.ceil(0.5 * np.pi * radius / 0.3)))
    a = np.linspace(-0.5 * np.pi, 0.0, n_arc + 1)
    b = np.linspace(0.0, 0.5 * np.pi, n_arc + 1)
    first = np.column_stack([x_turn + radius * np.cos(a), radius + radius * np.sin(a)])
    second = np.column_stack([x_turn + radius * np.cos(b), lateral - radius + radius * np.sin(b)])
    pieces = [np.array([[0.0, 0.0]])]
    pieces.append(_straight(np.array([0.0, 0.0]), first[0]))
    pieces.append(first)
    pieces.append(_straight(first[-1], second[0]))
    pieces.append(second)
    pieces.append(_straight(second[-1], np.array([dx, lateral])))
    pieces.append(np.array([[dx, lateral]]))
    local = np.vstack(pieces)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(local, axis=0), axis=1) > 1e-6])
    local = local[keep]
    local[:, 1] *= side
    return end_xy + local @ to_local


def _straight(a: np.ndarray, b: np.ndarray, spacing_m: float = 0.5) -> np.ndarray:
    """Points strictly between a and b, about ``spacing_m`` apart."""
    n = int(np.floor(np.linalg.norm(b - a) / spacing_m))
    t = np.arange(1, n + 1) / (n + 1)
    return a + t[:, None] * (b - a)


def _headings(xy: np.ndarray) -> np.ndarray:
    """Heading of the segment leaving each point (the last point repeats the last segment)."""
    d = np.diff(xy, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.concatenate([h, h[-1:]])


class _Builder:
    """Accumulates points, nodes and lanes with 1-based ids."""

    def __init__(self) -> None:
        self.points: list[np.ndarray] = []
        self.node_pid: list[int] = []
        self.bnid: list[int] = []
        self.fnid: list[int] = []
        self.alley: list[int] = []
        self.kind: list[str] = []
        self.dist: list[float] = []
        self.dir: list[float] = []
        self.kappa: list[float] = []
        self.lw: list[float] = []
        self.rw: list[float] = []

    def node(self, xyz: np.ndarray) -> int:
        self.points.append(np.asarray(xyz, dtype=float))
        self.node_pid.append(len(self.points))
        return len(self.node_pid)

    def xy(self, nid: int) -> np.ndarray:
        return self.points[self.node_pid[nid - 1] - 1][:2]

    def lane(
        self,
        bnid: int,
        fnid: int,
        dist: float,
        heading: float,
        kappa: float,
        lw: float,
        rw: float,
        alley: int,
        kind: str = "alley",
    ) -> None:
        self.bnid.append(bnid)
        self.fnid.append(fnid)
        self.alley.append(alley)
        self.kind.append(kind)
        self.dist.append(float(dist))
        self.dir.append(float(np.arctan2(np.sin(heading), np.cos(heading))))
        self.kappa.append(float(kappa))
        self.lw.append(float(lw))
        self.rw.append(float(rw))

    def connection(
        self,
        start_node: int,
        target_node: int,
        start_xyz: np.ndarray,
        target_xyz: np.ndarray,
        arriving_xy: np.ndarray,
    ) -> None:
        """A U-turn chain of lanes from one alley end node to another."""
        turn = u_turn_xy(
            start_xyz[:2], float(np.arctan2(arriving_xy[1], arriving_xy[0])), target_xyz[:2]
        )
        z = np.linspace(start_xyz[2], target_xyz[2], len(turn))
        nodes = [start_node]
        nodes += [self.node(np.array([*p, h])) for p, h in zip(turn[1:-1], z[1:-1], strict=True)]
        nodes.append(target_node)
        xy = np.array([self.xy(n) for n in nodes])
        heading, arc = _headings(xy), polyline_arc_length(xy)
        kappa = np.gradient(np.unwrap(heading), arc)
        free = MAX_TURN_RADIUS_M
        for k in range(len(nodes) - 1):
            self.lane(nodes[k], nodes[k + 1], arc[k], heading[k], kappa[k], free, free, -1, "uturn")

    def build(self) -> VectorMap:
        bnid, fnid = np.array(self.bnid), np.array(self.fnid)
        n = len(bnid)
        blid, flid = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
        # A lane's successor is the one lane leaving its end node that does not lead straight
        # back (and its predecessor likewise); lanes by node, so this is linear in the lanes.
        leaving: dict[int, list[int]] = defaultdict(list)
        arriving: dict[int, list[int]] = defaultdict(list)
        for k, (b, f) in enumerate(zip(self.bnid, self.fnid, strict=True)):
            leaving[b].append(k)
            arriving[f].append(k)
        for k, (b, f) in enumerate(zip(self.bnid, self.fnid, strict=True)):
            after = [j for j in leaving.get(f, ()) if self.fnid[j] != b]
            before = [j for j in arriving.get(b, ()) if self.bnid[j] != f]
            flid[k] = after[0] + 1 if len(after) == 1 else 0
            blid[k] = before[0] + 1 if len(before) == 1 else 0
        return VectorMap(
            point_xyz_m=np.array(self.points).reshape(-1, 3),
            node_pid=np.array(self.node_pid, dtype=np.int64),
            lane_bnid=bnid.astype(np.int64),
            lane_fnid=fnid.astype(np.int64),
            lane_blid=blid,
            lane_flid=flid,
            lane_alley=np.array(self.alley, dtype=np.int64),
            lane_kind=np.array(self.kind, dtype=object),
            dt_dist_m=np.array(self.dist),
            dt_dir_rad=np.array(self.dir),
            dt_curvature_per_m=np.array(self.kappa),
            dt_lw_m=np.array(self.lw),
            dt_rw_m=np.array(self.rw),
        )


def _read_table(path: Path, columns: tuple[str, ...]) -> list[dict[str, str]]:
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            header = tuple(reader.fieldnames or ())
            missing = [c for c in columns if c not in header]
            if missing:
                raise VectorMapError(f"{path}: line 1: missing column {missing[0]!r}")
            return list(reader)
    except OSError as error:
        raise VectorMapError(f"{path}: cannot read: {error.strerror}") from None
    except UnicodeDecodeError as error:
        raise VectorMapError(f"{path}: not UTF-8 text (byte {error.start})") from None


def _num(path: Path, line: int, field: str, text: str | None) -> float:
    try:
        value = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise VectorMapError(f"{path}: line {line}: {field} = {text!r}: not a number") from None
    if not math.isfinite(value):
        raise VectorMapError(f"{path}: line {line}: {field} = {text!r}: not finite")
    return value
