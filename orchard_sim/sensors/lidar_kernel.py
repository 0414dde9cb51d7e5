"""The field LiDAR's per-return arithmetic in compiled loops (Numba).

What a return measures, whether it is detected and its intensity
(:meth:`orchard_sim.sensors.lidar.Lidar._field_returns`) are a dozen products per ray; as
NumPy operations over 28,800 rays they cost about 2.5 ms a scan in temporaries, here one loop.
The random draws are made by the caller, in NumPy, in the order they always were, so a scan
is the one it was.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def field_returns(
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
    n_rays: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured range (inf for none), detected, intensity (0-255) of each of ``n_rays``.

    ``idx`` are the rays that hit something; ``normal_draws`` and ``uniform_draws`` one
    standard normal and one uniform number for each of them; ``power_share`` the share of the
    beam's power each ray's surface reflects, or empty for the whole beam.
    """
    measured = np.full(n_rays, np.inf)
    returned = np.zeros(n_rays, np.bool_)
    intensity = np.zeros(n_rays, np.uint8)
    for k in range(len(idx)):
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
    return measured, returned, intensity
