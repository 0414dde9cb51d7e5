"""Local planners: the stage between the global path and the path follower.

Each control period the run loop hands a local planner every sensor message (it keeps what it
uses) and the localizer's estimate; it answers a :class:`~nav_stack.messages.LocalPlan`: the
path the controller is to follow and a speed limit. The controllers are unchanged underneath:
when the local plan's path is a new object the controller is reset on it (a detour path
starts where the robot is), and its command is scaled down to the speed limit (curvature
kept).

- ``follow_path``: the global path, no limit (what a run without a local planner does).
- ``obstacle_avoidance``: detects and tracks obstacles in the LiDAR
  (:mod:`nav_stack.perception.obstacles`) and, for each one ahead that intrudes on the
  robot's corridor (its half width plus ``clearance_m``):

  * a standing obstacle with room beside it within the alley (the detour keeps the chassis
    ``tree_clearance_m`` from every row line of the vector map): a detour, the path shifted
    sideways by the least offset that clears it, ramped in and out over ``ramp_m`` (a cosine
    ramp), then back on the lane;
  * a standing obstacle without such room, or a moving one (faster than
    ``moving_speed_mps``) whose predicted position over the next ``yield_horizon_s`` enters
    the corridor ahead: stop ``stop_gap_m`` before it (the speed limit falls so that braking
    at ``decel_mps2`` stops there) and wait until it is gone (walked out, taken away).

  The robot never reverses: the limit only ever slows it. A detour, once taken, is kept until
  the robot is past it, also when the obstacle is out of the LiDAR's view beside the robot.
  Detours whose ramps meet (two obstacles, or one seen differently from afar and from near)
  become one around everything both passed, on the side taken if that still clears it all,
  else on the other; if neither side clears it, the robot stops before it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from nav_stack.control.follower import SEARCH_WINDOW_M
from nav_stack.geometry import project_on_polyline
from nav_stack.messages import LidarScan, LocalPlan, NavContext, ObstacleTrack, PoseEstimate
from nav_stack.params import require_positive
from nav_stack.perception.obstacles import LidarObstacleDetector, ObstacleTracker, RowLines
from nav_stack.planning.path import PlannedPath
from nav_stack.planning.vector_map import VectorMap


class FollowPath:
    """The global path as it is: no obstacle handling (the default local planner)."""

    name = "follow_path"

    def __init__(self, context: NavContext) -> None:
        self.context = context
        self._path: PlannedPath | None = None

    def reset(self, path: PlannedPath, vector_map: VectorMap) -> None:
        """Follow ``path``."""
        self._path = path

    def sense(self, message: Any) -> None:
        """Nothing is used."""

    def plan(self, estimate: PoseEstimate | None, stamp_s: float) -> LocalPlan:
        """The global path, no speed limit."""
        assert self._path is not None, "reset() first"
        return LocalPlan(self._path, float("inf"), "clear")


@dataclass(frozen=True)
class Detour:
    """A sideways shift of the path around standing obstacles.

    Attributes:
        station_m: Where the obstacle is along the global path.
        offset_m: Shift of the path (left positive) while beside it.
        half_length_m: Half the stretch held at the full shift (obstacle and chassis).
        extent_m: (s_min, s_max, l_min, l_max): the stations and lateral offsets (left
            positive) the obstacles it passes span along the global path, so detours that
            meet can be merged into one that clears them all.
    """

    station_m: float
    offset_m: float
    half_length_m: float
    extent_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


def offset_profile(station_m: np.ndarray, detours: list[Detour], ramp_m: float) -> np.ndarray:
    """The path's sideways shift at each station: each detour's cosine ramps, largest wins."""
    out = np.zeros(len(station_m))
    for detour in detours:
        gap = np.abs(station_m - detour.station_m) - detour.half_length_m
        weight = np.where(
            gap <= 0.0, 1.0, np.where(gap < ramp_m, 0.5 * (1.0 + np.cos(np.pi * gap / ramp_m)), 0.0)
        )
        shift = weight * detour.offset_m
        out = np.where(np.abs(shift) > np.abs(out), shift, out)
    return out


def shifted_path(path: PlannedPath, start: int, offset_m: np.ndarray) -> PlannedPath:
    """``path`` from point ``start`` on, each point moved ``offset_m`` to its left."""
    heading = path.heading_rad[start:]
    left = np.column_stack([-np.sin(heading), np.cos(heading)])
    xy = path.points_xy_m[start:] + offset_m[:, None] * left
    step = np.diff(xy, axis=0)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(step, axis=1))])
    if len(xy) < 2:
        return PlannedPath(
            xy, heading, np.zeros(len(xy)), arc, path.speed_mps[start:], path.in_turn[start:]
        )
    seg_heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    new_heading = np.concatenate([seg_heading, seg_heading[-1:]])
    # Keep the original turn count of the heading (unwrapped like the path's).
    new_heading += 2.0 * np.pi * np.round((heading[0] - new_heading[0]) / (2.0 * np.pi))
    curvature = np.gradient(new_heading, np.maximum.accumulate(arc + 1e-9 * np.arange(len(arc))))
    return PlannedPath(
        xy, new_heading, curvature, arc, path.speed_mps[start:].copy(), path.in_turn[start:].copy()
    )


class ObstacleAvoidance:
    """Detour around standing obstacles with room beside them; stop for the others.

    See the module docstring for the behaviour.

    Args:
        context: The robot's footprint and limits.
        clearance_m: Gap kept between the chassis and an obstacle's points when passing it.
        tree_clearance_m: Gap kept between the chassis and every row line on a detour.
        lookahead_m: Obstacles farther ahead along the path are not acted on.
        stop_gap_m: Where the robot stops before an obstacle it cannot pass.
        ramp_m: Length of the detour's ramps in and out.
        moving_speed_mps: Tracks faster than this are moving (yielded to, never passed).
        yield_horizon_s: How far ahead a moving obstacle's path is predicted.
        decel_mps2: Braking the speed limit allows for.
        min_height_m, max_height_m, row_clearance_m, max_range_m: The detector's
            (:class:`~nav_stack.perception.obstacles.LidarObstacleDetector`).
    """

    name = "obstacle_avoidance"

    def __init__(
        self,
        context: NavContext,
        clearance_m: float = 0.4,
        tree_clearance_m: float = 0.25,
        lookahead_m: float = 12.0,
        stop_gap_m: float = 1.0,
        ramp_m: float = 4.0,
        moving_speed_mps: float = 0.3,
        yield_horizon_s: float = 4.0,
        decel_mps2: float = 0.5,
        min_height_m: float = 0.18,
        max_height_m: float = 0.4,
        row_clearance_m: float = 0.8,
        max_range_m: float = 15.0,
    ) -> None:
        require_positive(
            clearance_m=clearance_m,
            lookahead_m=lookahead_m,
            stop_gap_m=stop_gap_m,
            ramp_m=ramp_m,
            moving_speed_mps=moving_speed_mps,
            yield_horizon_s=yield_horizon_s,
            decel_mps2=decel_mps2,
        )
        if tree_clearance_m < 0.0:
            raise ValueError(f"tree_clearance_m = {tree_clearance_m}: must be >= 0")
        self.context = context
        self.clearance_m = clearance_m
        self.tree_clearance_m = tree_clearance_m
        self.lookahead_m = lookahead_m
        self.stop_gap_m = stop_gap_m
        self.ramp_m = ramp_m
        self.moving_speed_mps = moving_speed_mps
        self.yield_horizon_s = yield_horizon_s
        self.decel_mps2 = decel_mps2
        self._detector_params = {
            "min_height_m": min_height_m,
            "max_height_m": max_height_m,
            "row_clearance_m": row_clearance_m,
            "max_range_m": max_range_m,
        }
        self.detector: LidarObstacleDetector | None = None
        self.tracker = ObstacleTracker()
        self._global: PlannedPath | None = None
        self._path: PlannedPath | None = None
        self._rows: RowLines | None = None
        self._scans: list[LidarScan] = []
        self._detours: list[Detour] = []
        self._index = 0

    def reset(self, path: PlannedPath, vector_map: VectorMap) -> None:
        """Plan around obstacles on ``path`` from its start; the vector map gives the rows."""
        self._global = self._path = path
        self._rows = RowLines(vector_map)
        self.detector = LidarObstacleDetector(
            self._rows,
            min_height_m=self._detector_params["min_height_m"],
            max_height_m=self._detector_params["max_height_m"],
            row_clearance_m=self._detector_params["row_clearance_m"],
            max_range_m=self._detector_params["max_range_m"],
        )
        self.tracker.reset()
        self._scans = []
        self._detours = []
        self._index = 0

    def sense(self, message: Any) -> None:
        """Keep LiDAR scans for the next :meth:`plan`."""
        if isinstance(message, LidarScan):
            self._scans.append(message)

    def plan(self, estimate: PoseEstimate | None, stamp_s: float) -> LocalPlan:
        """The path to follow and the speed limit now."""
        assert self._global is not None and self._path is not None and self.detector
        if (
            estimate is None
            or estimate.mode == "lost"
            or not np.all(np.isfinite(estimate.position_m))
        ):
            self._scans = []
            return LocalPlan(self._path, float("inf"), "clear")
        for scan in self._scans:
            clusters = self.detector.detect(scan, estimate)
            self.tracker.update(scan.stamp_s + 0.5 * scan.sweep_duration_s, clusters)
        self._scans = []
        tracks = self.tracker.tracks(stamp_s)
        path = self._global
        spacing = max(float(path.arc_length_m[1] - path.arc_length_m[0]), 1e-3)
        xy = np.asarray(estimate.position_m[:2], dtype=float)
        self._index = path.project(xy, self._index, int(SEARCH_WINDOW_M / spacing))
        s_robot = float(path.arc_length_m[self._index])
        half_length = 0.5 * self.context.footprint_length_m
        half_width = 0.5 * self.context.footprint_width_m
        block_station = np.inf
        seen: list[Detour] = []
        lo = max(0, self._index - int(2.0 / spacing))
        hi = min(len(path.points_xy_m), self._index + int(self.lookahead_m / spacing) + 1)
        for track in tracks:
            if float(np.linalg.norm(track.velocity_mps)) > self.moving_speed_mps:
                block_station = min(block_station, self._intrusion(track, lo, hi, s_robot))
                continue
            outline = track.outline_xy_m if len(track.outline_xy_m) else track.position_m[None]
            seen_at = project_on_polyline(
                outline, path.points_xy_m[lo:hi], path.arc_length_m[lo:hi]
            )
            s_min, s_max = float(seen_at.arc_length_m.min()), float(seen_at.arc_length_m.max())
            l_min, l_max = float(seen_at.lateral_m.min()), float(seen_at.lateral_m.max())
            band = half_width + self.clearance_m
            if s_max < s_robot - half_length or l_min >= band or l_max <= -band:
                continue  # behind, or clear of the corridor
            detour = self._detour_around(s_min, s_max, l_min, l_max)
            if detour is None:
                block_station = min(block_station, s_min)
            else:
                seen.append(detour)
        changed, blocked = self._commit(seen, s_robot)
        block_station = min(block_station, blocked)
        if changed:
            self._path = self._rebuilt(self._index)
        limit = float("inf")
        state = "detour" if self._detours else "clear"
        if np.isfinite(block_station):
            gap = block_station - s_robot - half_length - self.stop_gap_m
            limit = float(np.sqrt(2.0 * self.decel_mps2 * max(gap, 0.0)))
            if limit < 0.05:
                limit, state = 0.0, "wait"
        return LocalPlan(self._path, limit, state, tracks)

    def _station(self, xy_m: np.ndarray, lo: int, hi: int) -> tuple[float, float]:
        """Station on the global path (within points lo..hi) and lateral offset of a point."""
        path = self._global
        assert path is not None
        j = path.project(np.asarray(xy_m, dtype=float), lo, hi - lo)
        return float(path.arc_length_m[j]), path.lateral_error_m(np.asarray(xy_m), j)

    def _intrusion(self, track: ObstacleTrack, lo: int, hi: int, s_robot: float) -> float:
        """Nearest station ahead where a moving track's predicted path enters the corridor."""
        reach = track.radius_m + 0.5 * self.context.footprint_width_m + self.clearance_m
        best = np.inf
        for t in np.arange(0.0, self.yield_horizon_s + 1e-9, 0.25):
            station, lateral = self._station(track.position_m + track.velocity_mps * t, lo, hi)
            ahead = station - s_robot
            if (
                abs(lateral) < reach
                and -0.5 * self.context.footprint_length_m < ahead < self.lookahead_m
            ):
                best = min(best, station - track.radius_m)
        return best

    def _detour_around(
        self, s_min: float, s_max: float, l_min: float, l_max: float, side: float | None = None
    ) -> Detour | None:
        """The least sideways shift that passes standing obstacles within the alley, if any.

        The obstacles span stations ``s_min..s_max`` and lateral offsets ``l_min..l_max``
        along the global path. With ``side`` given, a shift to its side (its sign) is tried
        first.
        """
        band = 0.5 * self.context.footprint_width_m + self.clearance_m
        half_length = 0.5 * (s_max - s_min) + 0.5 * self.context.footprint_length_m
        half_length += self.clearance_m
        options = sorted((l_max + band, l_min - band), key=abs)
        if side is not None:
            options.sort(key=lambda offset: np.sign(offset) != np.sign(side))
        for offset in options:
            detour = Detour(
                0.5 * (s_min + s_max), offset, half_length, (s_min, s_max, l_min, l_max)
            )
            if self._clear_of_rows(detour):
                return detour
        return None

    def _clear_of_rows(self, detour: Detour) -> bool:
        """Whether the chassis keeps ``tree_clearance_m`` from every row line on the detour."""
        path = self._global
        assert path is not None and self._rows is not None
        arc = path.arc_length_m
        span = detour.half_length_m + self.ramp_m
        sel = np.flatnonzero(np.abs(arc - detour.station_m) <= span)
        if len(sel) == 0:
            return True
        shift = offset_profile(arc[sel], [detour], self.ramp_m)
        heading = path.heading_rad[sel]
        xy = path.points_xy_m[sel] + shift[:, None] * np.column_stack(
            [-np.sin(heading), np.cos(heading)]
        )
        needed = 0.5 * self.context.footprint_width_m + self.tree_clearance_m
        return bool(np.all(self._rows.distance_m(xy) >= needed))

    def _commit(self, seen: list[Detour], s_robot: float) -> tuple[bool, float]:
        """Merge this period's detours into the ones taken.

        Returns:
            Whether the path must change, and the station of an obstacle no detour can
            pass (inf if none): detours that meet are merged, and a merged one may find no
            side that clears everything.
        """
        changed = False  # a detour passed needs no new path: the rest of it is unshifted
        kept = [d for d in self._detours if d.station_m + d.half_length_m + self.ramp_m > s_robot]
        blocked = np.inf
        for new in seen:
            # Detours meet when one's plateau and ramps reach the other's plateau.
            meeting = [
                k
                for k, d in enumerate(kept)
                if abs(d.station_m - new.station_m)
                < d.half_length_m + new.half_length_m + self.ramp_m
            ]
            if not meeting:
                kept.append(new)
                changed = True
                continue
            first = kept[meeting[0]]
            extents = [new.extent_m] + [kept[k].extent_m for k in meeting]
            union = (
                min(e[0] for e in extents),
                max(e[1] for e in extents),
                min(e[2] for e in extents),
                max(e[3] for e in extents),
            )
            merged = self._detour_around(*union, side=first.offset_m)
            if merged is None:
                blocked = min(blocked, union[0])
                continue  # keep the detours taken; the robot stops before the obstacle
            same = (
                len(meeting) == 1
                and np.sign(merged.offset_m) == np.sign(first.offset_m)
                and abs(merged.offset_m) <= abs(first.offset_m) + 0.1
                and merged.half_length_m <= first.half_length_m + 0.1
                and abs(merged.station_m - first.station_m) <= 0.1
            )
            if same:
                continue  # nothing new: keep the path (never shrink a detour taken)
            for k in sorted(meeting, reverse=True):
                kept.pop(k)
            kept.append(merged)
            changed = True
        self._detours = kept
        return changed, blocked

    def _rebuilt(self, start: int) -> PlannedPath:
        """The global path from point ``start`` on with the detours taken."""
        path = self._global
        assert path is not None
        arc = path.arc_length_m[start:]
        shift = offset_profile(arc, self._detours, self.ramp_m)
        # The path still ends where the planner's does: the shift tapers off before the end.
        to_end = np.clip((path.length_m - arc) / self.ramp_m, 0.0, 1.0)
        shift *= 0.5 * (1.0 - np.cos(np.pi * to_end))
        return shifted_path(path, start, shift)
