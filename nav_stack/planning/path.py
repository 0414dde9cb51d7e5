"""A path to follow: dense points with heading, curvature and a speed profile."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nav_stack.geometry import polyline_arc_length

PATH_SPACING_M = 0.1
"""Paths are resampled to about this spacing."""


@dataclass(frozen=True, eq=False)
class PlannedPath:
    """A planned path in the map frame.

    Attributes:
        points_xy_m: (N, 2) points about 0.1 m apart.
        heading_rad: (N,) direction of travel (unwrapped).
        curvature_per_m: (N,) signed curvature, left positive.
        arc_length_m: (N,) distance from the start.
        speed_mps: (N,) speed to drive at each point (zero at the end).
        in_turn: (N,) True on headland turns.
    """

    points_xy_m: np.ndarray
    heading_rad: np.ndarray
    curvature_per_m: np.ndarray
    arc_length_m: np.ndarray
    speed_mps: np.ndarray
    in_turn: np.ndarray

    @property
    def length_m(self) -> float:
        """Total length."""
        return float(self.arc_length_m[-1])

    @property
    def start_xy_yaw(self) -> tuple[float, float, float]:
        """First point and its heading."""
        x, y = self.points_xy_m[0]
        return float(x), float(y), float(self.heading_rad[0])

    def planned_duration_s(self) -> float:
        """Time to drive the path at its speed profile (ignoring the final stop)."""
        ds = np.diff(self.arc_length_m)
        v = 0.5 * (self.speed_mps[1:] + self.speed_mps[:-1])
        return float(np.sum(ds / np.maximum(v, 0.05)))

    def project(self, xy_m: np.ndarray, start: int = 0, window: int | None = None) -> int:
        """Index of the path point closest to ``xy_m`` among ``start .. start + window``."""
        stop = (
            len(self.points_xy_m) if window is None else min(len(self.points_xy_m), start + window)
        )
        d = np.linalg.norm(self.points_xy_m[start:stop] - xy_m, axis=1)
        return start + int(np.argmin(d))

    def lateral_error_m(self, xy_m: np.ndarray, index: int) -> float:
        """Signed distance of ``xy_m`` to the left of the path at point ``index``."""
        h = self.heading_rad[index]
        d = xy_m - self.points_xy_m[index]
        return float(-np.sin(h) * d[0] + np.cos(h) * d[1])

    @classmethod
    def from_polyline(
        cls,
        points_xy_m: np.ndarray,
        in_turn: np.ndarray,
        cruise_speed_mps: float,
        turn_speed_mps: float,
        max_decel_mps2: float,
    ) -> PlannedPath:
        """Resample a polyline and give it a speed profile.

        The speed is ``cruise_speed_mps`` on alleys and ``turn_speed_mps`` on turns, lowered
        ahead of each turn and of the end so that braking at ``max_decel_mps2`` reaches it.

        Args:
            points_xy_m: (M, 2) polyline.
            in_turn: (M,) whether each vertex lies on a headland turn.
            cruise_speed_mps: Speed along alleys.
            turn_speed_mps: Speed on turns.
            max_decel_mps2: Deceleration the profile allows.
        """
        keep = np.concatenate([[True], np.linalg.norm(np.diff(points_xy_m, axis=0), axis=1) > 1e-9])
        points_xy_m, in_turn = points_xy_m[keep], np.asarray(in_turn)[keep]
        arc = polyline_arc_length(points_xy_m)
        n = max(2, int(np.ceil(arc[-1] / PATH_SPACING_M)) + 1)
        s = np.linspace(0.0, arc[-1], n)
        xy = np.column_stack([np.interp(s, arc, points_xy_m[:, k]) for k in range(2)])
        # Heading of the polyline's segments, smoothed over ~0.5 m so that vertices do not
        # make steps; curvature is its derivative.
        seg = np.diff(points_xy_m, axis=0)
        seg_heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        mid = 0.5 * (arc[1:] + arc[:-1])
        heading = np.interp(s, mid, seg_heading)
        kernel = np.ones(5) / 5.0
        padded = np.concatenate([np.full(2, heading[0]), heading, np.full(2, heading[-1])])
        heading = np.convolve(padded, kernel, mode="valid")
        curvature = np.gradient(heading, s)
        turn = np.interp(s, arc, in_turn.astype(float)) > 0.0
        speed = np.where(turn, turn_speed_mps, cruise_speed_mps)
        speed[-1] = 0.0
        # Backward pass: v_i <= sqrt(v_{i+1}^2 + 2 a ds).
        ds = np.diff(s)
        for i in range(n - 2, -1, -1):
            speed[i] = min(speed[i], np.sqrt(speed[i + 1] ** 2 + 2.0 * max_decel_mps2 * ds[i]))
        return cls(xy, heading, curvature, s, speed, turn)
