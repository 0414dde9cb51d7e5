"""The field LiDAR's per-return arithmetic in compiled loops (Numba).

What a return measures, whether it is detected and its intensity
(:meth:`orchard_sim.sensors.lidar.Lidar._field_returns`) are a dozen products per ray; as
NumPy operations over 28,800 rays they cost about 2.5 ms a scan in temporaries, here one loop.
So are the mixed pixels at edges (:func:`footprint_edges_block`, :func:`footprint_mix`), the grass
returns (:func:`rays_on`, :func:`grass_ranges`) and the returns a scan keeps
(:func:`kept_returns`). The random draws are made by the caller, in NumPy, in the order they
always were, and every number is the one NumPy made of them, so a scan is the one it was
(``tests/sensors/test_kernels.py`` holds each kernel to the NumPy it replaced).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def field_returns_block(
    start: int,
    stop: int,
    idx: np.ndarray,
    face: np.ndarray,
    distance_m: np.ndarray,
    laser: np.ndarray,
    range_offset_m: np.ndarray,
    world_dirs: np.ndarray,
    face_normal: np.ndarray,
    face_category: np.ndarray,
    reflectivity_by_category: np.ndarray,
    power_share: np.ndarray,
    range_noise_m: float,
    range_noise_per_m: float,
    rated_range_m: float,
    detection_exponent: float,
    normal_draws: np.ndarray,
    uniform_draws: np.ndarray,
    measured: np.ndarray,
    returned: np.ndarray,
    intensity: np.ndarray,
) -> None:
    """Measured range, detection and intensity (0-255) of the hits ``idx[start:stop]``.

    ``normal_draws`` and ``uniform_draws`` hold one standard normal and one uniform number for
    each hit; ``power_share`` the share of the beam's power each ray's surface reflects, or
    empty for the whole beam. Written into ``measured`` (inf for none), ``returned`` and
    ``intensity``, each ray's slot only: blocks can run on several threads
    (:class:`~orchard_sim.sensors.blocks.BlockRunner`).
    """
    for k in range(start, stop):
        ray = idx[k]
        f = face[ray]
        d = distance_m[ray]
        sigma = range_noise_m + range_noise_per_m * d
        measured[ray] = d + range_offset_m[laser[ray]] + sigma * normal_draws[k]
        dot = (
            np.float64(face_normal[f, 0]) * world_dirs[ray, 0]
            + np.float64(face_normal[f, 1]) * world_dirs[ray, 1]
            + np.float64(face_normal[f, 2]) * world_dirs[ray, 2]
        )
        cos_incidence = abs(dot)
        reflectivity = reflectivity_by_category[face_category[f]]
        # Received power against a 10 % target at normal incidence at the rated range; the
        # detection probability is a logistic in its dB margin.
        ratio = rated_range_m / max(d, 0.1)
        power_ratio = reflectivity * cos_incidence * (ratio * ratio) / 0.1
        share = 1.0
        if len(power_share) > 0:
            share = power_share[ray]
            power_ratio = power_ratio * share
        detect = 0.0
        if power_ratio > 0.0:
            detect = 1.0 / (1.0 + power_ratio ** (-detection_exponent))
        returned[ray] = uniform_draws[k] < detect
        intensity[ray] = np.uint8(
            min(np.round(255.0 * reflectivity * cos_incidence * share), 255.0)
        )


@numba.njit(cache=True, nogil=True)
def footprint_edges_block(
    first_column: int,
    stop_column: int,
    distance_m: np.ndarray,
    face: np.ndarray,
    face_category: np.ndarray,
    face_element: np.ndarray,
    n_lasers: int,
    edge_min_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Consecutive firings of a laser on two different objects more than ``edge_min_m`` apart.

    Rays are column-major (ray = column x ``n_lasers`` + laser); the last column's next is the
    first. Returns, in column then laser order, the column before each edge after the columns
    ``first_column`` to ``stop_column - 1``, its laser and the column after it. The blocks'
    edges, concatenated in block order, are the whole scan's in its order.
    """
    n_cols = len(distance_m) // n_lasers
    size = (stop_column - first_column) * n_lasers
    cols = np.empty(size, np.int64)
    lasers = np.empty(size, np.int64)
    next_cols = np.empty(size, np.int64)
    g = 0
    for c in range(first_column, stop_column):
        following = (c + 1) % n_cols
        for laser in range(n_lasers):
            ray = c * n_lasers + laser
            other = following * n_lasers + laser
            d, e = distance_m[ray], distance_m[other]
            if not (np.isfinite(d) and np.isfinite(e)) or not abs(d - e) > edge_min_m:
                continue
            f, h = face[ray], face[other]
            category = face_category[f] if f >= 0 else -1
            next_category = face_category[h] if h >= 0 else -1
            element = face_element[f] if f >= 0 else -1
            next_element = face_element[h] if h >= 0 else -1
            if category == next_category and element == next_element:
                continue
            cols[g], lasers[g], next_cols[g] = c, laser, following
            g += 1
    return cols[:g], lasers[:g], next_cols[:g]


@numba.njit(cache=True, nogil=True)
def footprint_mix(
    cols: np.ndarray,
    lasers: np.ndarray,
    next_cols: np.ndarray,
    edge_at_rad: np.ndarray,
    step_rad: float,
    distance_m: np.ndarray,
    face: np.ndarray,
    face_category: np.ndarray,
    reflectivity_by_category: np.ndarray,
    n_lasers: int,
    divergence_rad: float,
    exit_width_m: float,
    pulse_resolution_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The ranges and faces after the footprints at the edges have merged their two surfaces.

    :meth:`orchard_sim.sensors.lidar.Lidar._footprint_returns`: first the firing before each
    edge (``edge_at_rad`` past it), then the firing after it (``step_rad - edge_at_rad``
    before it); each reads the ranges before any merge, the second writes last.
    """
    new_distance = distance_m.copy()
    new_face = face.copy()
    for side in range(2):
        for k in range(len(cols)):
            if side == 0:
                own, other, offset = cols[k], next_cols[k], edge_at_rad[k]
            else:
                own, other, offset = next_cols[k], cols[k], step_rad - edge_at_rad[k]
            near = min(
                distance_m[cols[k] * n_lasers + lasers[k]],
                distance_m[next_cols[k] * n_lasers + lasers[k]],
            )
            width_rad = divergence_rad + exit_width_m / near
            share = min(max((0.5 * width_rad - offset) / width_rad, 0.0), 0.5)
            if not share > 0.0:
                continue
            ray = own * n_lasers + lasers[k]
            far = other * n_lasers + lasers[k]
            r_own, r_far = distance_m[ray], distance_m[far]
            p_own = (
                (1.0 - share) * reflectivity_by_category[face_category[face[ray]]] / (r_own * r_own)
            )
            p_far = share * reflectivity_by_category[face_category[face[far]]] / (r_far * r_far)
            stronger = p_far > p_own
            if abs(r_own - r_far) < pulse_resolution_m:
                new_distance[ray] = (p_own * r_own + p_far * r_far) / (p_own + p_far)
                new_face[ray] = face[ray]
            else:
                new_distance[ray] = r_far if stronger else r_own
                new_face[ray] = face[far] if stronger else face[ray]
    return new_distance, new_face


@numba.njit(cache=True, nogil=True)
def rays_on(face: np.ndarray, face_category: np.ndarray, category: int) -> np.ndarray:
    """The rays (in order) whose hit face is of ``category``."""
    out = np.empty(len(face), np.int64)
    g = 0
    for ray in range(len(face)):
        if face[ray] >= 0 and face_category[face[ray]] == category:
            out[g] = ray
            g += 1
    return out[:g]


@numba.njit(cache=True, nogil=True)
def grass_ranges(
    rays: np.ndarray,
    distance_m: np.ndarray,
    face: np.ndarray,
    face_normal: np.ndarray,
    world_dirs: np.ndarray,
    depth_m: np.ndarray,
    grass_height_m: float,
) -> np.ndarray:
    """The ranges with the ground ``rays`` returned from ``depth_m`` below the grass top.

    :meth:`orchard_sim.sensors.lidar.Lidar._grass_returns`; the grazing angle's sine sums the
    dot product as NumPy's three-term einsum does, ``(x0 y0 + x2 y2) + x1 y1``.
    """
    out = distance_m.copy()
    for k in range(len(rays)):
        ray = rays[k]
        f = face[ray]
        sin_grazing = abs(
            (
                np.float64(face_normal[f, 0]) * world_dirs[ray, 0]
                + np.float64(face_normal[f, 2]) * world_dirs[ray, 2]
            )
            + np.float64(face_normal[f, 1]) * world_dirs[ray, 1]
        )
        above_soil = max(grass_height_m - depth_m[k], 0.0)
        shorter = above_soil / max(sin_grazing, 1e-3)
        out[ray] = max(distance_m[ray] - shorter, 0.5 * distance_m[ray])
    return out


@numba.njit(cache=True, nogil=True)
def kept_returns(
    returned: np.ndarray,
    measured_m: np.ndarray,
    min_range_m: float,
    max_range_m: float,
    dropout_draws: np.ndarray,
    dropout_probability: float,
    directions: np.ndarray,
    ring: np.ndarray,
    azimuth_rad: np.ndarray,
    time_offset_s: np.ndarray,
    intensity: np.ndarray,
    face: np.ndarray,
    face_category: np.ndarray,
    face_element: np.ndarray,
) -> tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
]:
    """The returns a scan keeps (detected, within range, not dropped) and their fields.

    One pass where NumPy made a mask and nine gathers over 28,800 rays (about 1.5 ms a scan).
    Returns points (the believed direction times the range), ranges, rings, azimuths, time
    offsets, intensities (empty if ``intensity`` is) and the labels: category and element
    (-1 for none).
    """
    n = len(measured_m)
    keep = np.empty(n, np.int64)
    k = 0
    for ray in range(n):
        r = measured_m[ray]
        if (
            returned[ray]
            and r >= min_range_m
            and r <= max_range_m
            and dropout_draws[ray] >= dropout_probability
        ):
            keep[k] = ray
            k += 1
    points = np.empty((k, 3))
    range_m = np.empty(k)
    rings = np.empty(k, ring.dtype)
    azimuths = np.empty(k, azimuth_rad.dtype)
    offsets = np.empty(k, time_offset_s.dtype)
    intensities = np.empty(k if len(intensity) else 0, intensity.dtype)
    category = np.full(k, -1, np.int16)
    element = np.full(k, -1, np.int32)
    for j in range(k):
        ray = keep[j]
        r = measured_m[ray]
        for i in range(3):
            points[j, i] = directions[ray, i] * r
        range_m[j] = r
        rings[j] = ring[ray]
        azimuths[j] = azimuth_rad[ray]
        offsets[j] = time_offset_s[ray]
        if len(intensity):
            intensities[j] = intensity[ray]
        f = face[ray]
        if f >= 0:
            category[j] = face_category[f]
            element[j] = face_element[f]
    return points, range_m, rings, azimuths, offsets, intensities, category, element
