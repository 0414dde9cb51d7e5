"""The geometry both sides share: rotations, geodetic frames and polylines, on NumPy arrays.

Quaternions are (w, x, y, z). The rotation helpers run in the localizers' 200 Hz loops, where
``scipy.spatial.transform.Rotation``'s per-call overhead (~20 µs) would dominate; they are
checked against SciPy in the tests. ``quat_to_matrix``, ``quat_yaw_rad`` and
``project_on_polyline`` take one item or a stack of them.

The simulator imports this module (its one home for these conventions); this module imports
nothing of the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pymap3d
from scipy.spatial import cKDTree

GeodeticOrigin = tuple[float, float, float]
"""Latitude (deg), longitude (deg) and ellipsoidal height (m) of a local ENU frame's origin."""


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix of v: ``skew(a) @ b == cross(a, b)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def quat_to_matrix(q_wxyz: npt.ArrayLike) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4); not normalised here."""
    q = np.asarray(q_wxyz, dtype=float)
    if q.ndim == 1:  # one quaternion: NumPy scalars are ~3x faster than 0-d arrays
        return _rotation_matrix(*q)
    return np.moveaxis(_rotation_matrix(*np.moveaxis(q, -1, 0)), (0, 1), (-2, -1))


def _rotation_matrix(w: Any, x: Any, y: Any, z: Any) -> np.ndarray:
    """(3, 3, ...) rotation matrix of quaternion components (scalars or arrays)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def unit_quat(q_wxyz: npt.ArrayLike) -> np.ndarray:
    """Quaternions (..., 4) scaled to unit length."""
    q = np.asarray(q_wxyz, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def matrix_to_quat(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    quat = np.array(q, dtype=float)
    return quat / np.linalg.norm(quat) * (1.0 if quat[0] >= 0 else -1.0)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation vector (axis times angle, radians)."""
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        q = np.array([1.0, *(0.5 * rotvec)])
        return q / np.linalg.norm(q)
    half = 0.5 * angle
    return np.array([np.cos(half), *(np.sin(half) / angle * rotvec)])


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion of intrinsic z-y'-x'' (yaw, then pitch, then roll) Euler angles."""
    cr, sr = np.cos(0.5 * roll_rad), np.sin(0.5 * roll_rad)
    cp, sp = np.cos(0.5 * pitch_rad), np.sin(0.5 * pitch_rad)
    cy, sy = np.cos(0.5 * yaw_rad), np.sin(0.5 * yaw_rad)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_yaw_rad(q_wxyz: npt.ArrayLike) -> np.ndarray:
    """Heading (...,) of the body x axis (z-y-x Euler yaw) of quaternions (..., 4), wrapped."""
    return _yaw(*np.moveaxis(np.asarray(q_wxyz, dtype=float), -1, 0))


def yaw_of(q_wxyz: npt.ArrayLike) -> float:
    """Heading of the body x axis (z-y-x Euler yaw) of one quaternion."""
    return float(_yaw(*np.asarray(q_wxyz, dtype=float)))


def _yaw(w: Any, x: Any, y: Any, z: Any) -> Any:
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# ---------------------------------------------------------------------------------------------
# Geodetic frames (WGS-84, through pymap3d).
# ---------------------------------------------------------------------------------------------


def rotation_fit_2d(source_xy: np.ndarray, target_xy: np.ndarray) -> np.ndarray:
    """The rotation (2, 2) best mapping ``source_xy`` (N, 2) onto ``target_xy`` (N, 2).

    About their centroids, least squares (Kabsch/Umeyama without scale; never a reflection).

    The translation that goes with it is ``target.mean(0) - source.mean(0) @ rotation.T``.
    """
    a = source_xy - source_xy.mean(0)
    b = target_xy - target_xy.mean(0)
    u, _, vt = np.linalg.svd(a.T @ b)
    rotation = (u @ vt).T
    if np.linalg.det(rotation) < 0:
        vt[-1] *= -1
        rotation = (u @ vt).T
    return rotation


def geodetic_to_enu(
    latitude_deg: npt.ArrayLike,
    longitude_deg: npt.ArrayLike,
    height_m: npt.ArrayLike,
    origin: GeodeticOrigin,
) -> np.ndarray:
    """East, north, up (..., 3) in metres of geodetic points in the ENU frame at ``origin``."""
    e, n, u = pymap3d.geodetic2enu(latitude_deg, longitude_deg, height_m, *origin, deg=True)
    return np.stack(np.broadcast_arrays(e, n, u), axis=-1).astype(float)


def enu_to_geodetic(enu_m: npt.ArrayLike, origin: GeodeticOrigin) -> np.ndarray:
    """Latitude (deg), longitude (deg), ellipsoidal height (m), (..., 3), of ENU points."""
    e, n, u = np.moveaxis(np.asarray(enu_m, dtype=float), -1, 0)
    lat, lon, h = pymap3d.enu2geodetic(e, n, u, *origin, deg=True)
    return np.stack(np.broadcast_arrays(lat, lon, h), axis=-1).astype(float)


# ---------------------------------------------------------------------------------------------
# Polylines.
# ---------------------------------------------------------------------------------------------


def polyline_arc_length(points_m: np.ndarray) -> np.ndarray:
    """Distance (N,) along a polyline (N, D) from its first vertex."""
    steps = np.linalg.norm(np.diff(points_m, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


@dataclass(frozen=True, eq=False)
class PolylineProjection:
    """Where query points fall on a polyline (see :func:`project_on_polyline`).

    Attributes:
        closest_xy_m: (N, 2) the closest point of the polyline.
        segment: (N,) index of the segment it lies on (vertex ``segment`` to ``segment + 1``).
        fraction: (N,) position of the query's foot along that segment, *not* clamped: below 0
            or above 1 the query lies before the segment's start or past its end.
        arc_length_m: (N,) distance along the polyline to the closest point.
        lateral_m: (N,) signed offset of the query to the left of the segment's direction.
        tangent: (N, 2) unit direction of the segment.
        distance_m: (N,) distance from the query to the closest point.
    """

    closest_xy_m: np.ndarray
    segment: np.ndarray
    fraction: np.ndarray
    arc_length_m: np.ndarray
    lateral_m: np.ndarray
    tangent: np.ndarray
    distance_m: np.ndarray


def project_on_polyline(
    points_xy_m: np.ndarray,
    line_xy_m: np.ndarray,
    arc_length_m: np.ndarray | None = None,
) -> PolylineProjection:
    """Closest point of a polyline (M >= 2, 2) to each query point (N, 2).

    The candidates for each query are the segments touching its two nearest vertices (found in
    a k-d tree), so the cost is O(N log M). That is the true closest point whenever the closest
    segment touches one of those vertices: always for straight or gently curving lines (rows,
    lanes, planned paths) and points near them; a polyline that folds back close to itself can
    fool it. On ties the lower segment index wins.

    Args:
        points_xy_m: Query points.
        line_xy_m: The polyline's vertices (a repeated vertex is a segment of no length, with
            a zero tangent).
        arc_length_m: The stations of the vertices (M,), when the polyline has its own (a
            planned path's); by default the distance along it.
    """
    points = np.asarray(points_xy_m, dtype=float).reshape(-1, 2)
    line = np.asarray(line_xy_m, dtype=float)
    n_segments = len(line) - 1
    _, nearest = cKDTree(line).query(points, k=min(2, len(line)))
    nearest = np.asarray(nearest).reshape(len(points), -1)
    # The segments before and after each of the nearest vertices, in ascending order.
    candidates = np.sort(
        np.clip(np.concatenate([nearest - 1, nearest], axis=1), 0, n_segments - 1), axis=1
    )
    a = line[candidates]
    ab = line[candidates + 1] - a
    rel = points[:, None] - a
    tiny = np.finfo(float).tiny  # a repeated vertex: a segment of no length, fraction 0
    fraction = np.einsum("nck,nck->nc", rel, ab) / np.maximum(
        np.einsum("nck,nck->nc", ab, ab), tiny
    )
    closest = a + np.clip(fraction, 0.0, 1.0)[..., None] * ab
    distance = np.linalg.norm(points[:, None] - closest, axis=2)
    best = np.argmin(distance, axis=1)
    rows = np.arange(len(points))
    segment = candidates[rows, best]
    ab_best = ab[rows, best]
    tangent = ab_best / np.maximum(np.linalg.norm(ab_best, axis=1), tiny)[:, None]
    rel_best = rel[rows, best]
    arc = polyline_arc_length(line) if arc_length_m is None else np.asarray(arc_length_m)
    along = np.clip(fraction[rows, best], 0.0, 1.0) * (arc[segment + 1] - arc[segment])
    return PolylineProjection(
        closest_xy_m=closest[rows, best],
        segment=segment,
        fraction=fraction[rows, best],
        arc_length_m=arc[segment] + along,
        lateral_m=tangent[:, 0] * rel_best[:, 1] - tangent[:, 1] * rel_best[:, 0],
        tangent=tangent,
        distance_m=distance[rows, best],
    )
