"""The wire footprint's per-firing geometry in compiled loops (Numba).

:meth:`orchard_sim.sensors.wire_footprint.WireFootprint.covered` tests every firing of a
scan: which ones pass through the wires' height band (all 28,800), and for the couple of
thousand the coarse Embree filter keeps, the closest approach to the wire and the share of the
footprint it covers. As NumPy operations on arrays that size they cost about 2 ms a scan in
temporaries and gathers; here two loops. Every value is the one NumPy computed, to the bit
(the closed loop downstream, KISS-ICP in a factor graph, turns a 1e-13 m change into a
different run): a three-term ``np.einsum("ij,ij->i")`` sums ``(x0 y0 + x2 y2) + x1 y1`` (its
two-lane SIMD loop), ``np.linalg.norm(axis=1)`` sums ``(x0^2 + x1^2) + x2^2``, and the
kernels write them so; ``tests/sensors/test_kernels.py`` holds them to the NumPy expressions.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def wire_band(
    origins_m: np.ndarray,
    directions: np.ndarray,
    limit_m: np.ndarray,
    max_range_m: float,
    low_m: float,
    high_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The firings whose heights over their tested range meet the band ``low_m..high_m``.

    Returns their indices, and for Embree their float32 origins, directions and ranges
    (``min(limit_m, max_range_m)``).
    """
    n = len(origins_m)
    near = np.empty(n, np.int64)
    g = 0
    for i in range(n):
        reach = min(limit_m[i], max_range_m)
        z0 = np.float64(origins_m[i, 2])
        z1 = z0 + reach * np.float64(directions[i, 2])
        if max(z0, z1) >= low_m and min(z0, z1) <= high_m:
            near[g] = i
            g += 1
    origins = np.empty((g, 3), np.float32)
    dirs = np.empty((g, 3), np.float32)
    reach_out = np.empty(g, np.float32)
    for k in range(g):
        i = near[k]
        for j in range(3):
            origins[k, j] = np.float32(origins_m[i, j])
            dirs[k, j] = np.float32(directions[i, j])
        reach_out[k] = np.float32(min(limit_m[i], max_range_m))
    return near[:g], origins, dirs, reach_out


@numba.njit(cache=True, nogil=True)
def wire_coverage(
    ray: np.ndarray,
    wire: np.ndarray,
    origins_m: np.ndarray,
    directions: np.ndarray,
    start_m: np.ndarray,
    axis: np.ndarray,
    length_m: np.ndarray,
    radius_m: float,
    exit_width_m: float,
    exit_height_m: float,
    divergence_horizontal_rad: float,
    divergence_vertical_rad: float,
    limit_m: np.ndarray,
    max_range_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closest approach of each firing ``ray`` to its ``wire`` and the footprint's share.

    Returns whether the wire is covered nearer than the firing's own return (and than
    ``max_range_m``), the range along the firing to the closest approach, the share of the
    footprint the wire covers, and the unit direction from the origin to the wire's closest
    point; see :meth:`~orchard_sim.sensors.wire_footprint.WireFootprint.covered`.
    """
    k = len(ray)
    keep = np.empty(k, np.bool_)
    range_out = np.empty(k)
    share_out = np.empty(k)
    aim = np.empty((k, 3))
    for j in range(k):
        r, w = ray[j], wire[j]
        o0 = np.float64(origins_m[r, 0])
        o1 = np.float64(origins_m[r, 1])
        o2 = np.float64(origins_m[r, 2])
        d0 = np.float64(directions[r, 0])
        d1 = np.float64(directions[r, 1])
        d2 = np.float64(directions[r, 2])
        a0, a1, a2 = start_m[w, 0], start_m[w, 1], start_m[w, 2]
        u0, u1, u2 = axis[w, 0], axis[w, 1], axis[w, 2]
        # Closest approach of the ray o + t d to the span a + s u (s within the span).
        w0, w1, w2 = o0 - a0, o1 - a1, o2 - a2
        b = (d0 * u0 + d2 * u2) + d1 * u1
        dw = (d0 * w0 + d2 * w2) + d1 * w1
        uw = (u0 * w0 + u2 * w2) + u1 * w1
        denom = max(1.0 - b * b, 1e-12)
        s = min(max((uw - b * dw) / denom, 0.0), length_m[w])
        q0, q1, q2 = a0 + s * u0, a1 + s * u1, a2 + s * u2
        t = ((q0 - o0) * d0 + (q2 - o2) * d2) + (q1 - o1) * d1
        g0, g1, g2 = o0 + t * d0 - q0, o1 + t * d1 - q1, o2 + t * d2 - q2
        delta = math.sqrt((g0 * g0 + g1 * g1) + g2 * g2)
        # The footprint's full width across the wire (the ellipse along the gap).
        gap = max(delta, 1e-12)
        c0, c1, c2 = g0 / gap, g1 / gap, g2 / gap
        level = max(math.hypot(d0, d1), 1e-12)
        c_h = (c0 * d1 - c1 * d0) / level
        c_d = (c0 * d0 + c2 * d2) + c1 * d1
        c_v = math.sqrt(max(1.0 - c_h * c_h - c_d * c_d, 0.0))
        width_h = exit_width_m + divergence_horizontal_rad * t
        width_v = exit_height_m + divergence_vertical_rad * t
        width = math.hypot(width_h * c_h, width_v * c_v)
        lo = max(delta - radius_m, -0.5 * width)
        hi = min(delta + radius_m, 0.5 * width)
        share = min(max((hi - lo) / max(width, 1e-12), 0.0), 1.0)
        keep[j] = share > 0.0 and t > 0.0 and t < min(limit_m[r], max_range_m)
        range_out[j] = t
        share_out[j] = share
        aim[j, 0], aim[j, 1], aim[j, 2] = q0 - o0, q1 - o1, q2 - o2
        if keep[j]:
            m0, m1, m2 = aim[j, 0], aim[j, 1], aim[j, 2]
            norm = math.sqrt((m0 * m0 + m1 * m1) + m2 * m2)
            aim[j, 0], aim[j, 1], aim[j, 2] = m0 / norm, m1 / norm, m2 / norm
    return keep, range_out, share_out, aim
