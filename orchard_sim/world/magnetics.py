"""The orchard's own magnetic field: the steel trellis posts, magnetised by the Earth's.

A steel post is a long thin rod, so the Earth's field magnetises it mostly along its axis
(the demagnetising factor across a rod is ~0.5, along a 30:1 rod under 0.01), and a
uniformly magnetised thin rod is exactly a pair of magnetic charges +-q = m / l at its ends
(the "pole model"). Its field at r is

    B(r) = mu0 q / (4 pi) * ((r - r_top) / |r - r_top|^3 - (r - r_base) / |r - r_base|^3)

with the moment along the Earth's vertical component (down in the northern hemisphere).
Within a metre of a post that is a few microtesla against the Earth's ~50: degrees of compass
error, the disturbance near steel posts and fences field robots report.

The wires are left out: their field is hundreds to thousands of times smaller (worked for
the default 2.5 mm wire in the default site field, 28 uT north, 44 uT down):

- across itself a long rod has a demagnetising factor of 1/2, so even infinitely permeable
  steel takes M = 2 H = 83 A/m; a line dipole of m' = M pi r^2 = 1.6e-3 A m per metre gives
  B = mu0 m' / (2 pi rho^2) = 0.3 nT at 1 m, 1.3 nT at 0.5 m;
- along itself a wire on a north-south row is magnetised by the horizontal 22 A/m times the
  steel's relative permeability (a few hundred for low-carbon steel at these fields: 200 gives
  4,500 A/m), so its poles at the two anchors hold q = M pi r^2 = 0.09 A m each: 9 nT at 1 m
  from an anchor, 2 nT at 2 m, nothing along the alley between them.

Against the magnetometer's 300 nT noise (and the posts' microtesla) both are below what the
sensor resolves.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.spatial import cKDTree

MU0_OVER_4PI = 1.0e-7
"""mu0 / (4 pi), T m / A."""

REACH_M = 12.0
"""Posts farther than this add under 0.1 % of their 1 m field (1 / r^3): left out."""


class SteelPostField:
    """Field (tesla, ENU) of every post of an orchard at given points.

    Args:
        base_xyz_m: (N, 3) where each post meets the ground.
        top_height_m: Height of the posts above the ground.
        embedment_m: Depth of a post below the ground (its lower pole).
        axial_moment_am2: Magnitude of each post's axial moment.
        earth_field_enu_t: The Earth's field at the site: its vertical component's sign gives
            the moment's direction.
        reach_m: Posts farther than this from a point are left out of its field.
    """

    def __init__(
        self,
        base_xyz_m: np.ndarray,
        top_height_m: float,
        embedment_m: float,
        axial_moment_am2: float,
        earth_field_enu_t: np.ndarray,
        reach_m: float = REACH_M,
    ) -> None:
        self.reach_m = reach_m
        base = np.asarray(base_xyz_m, dtype=float).reshape(-1, 3)
        length = top_height_m + embedment_m
        up = np.array([0.0, 0.0, 1.0])
        self.top_m = base + top_height_m * up
        self.bottom_m = base - embedment_m * up
        # The moment points along the field's vertical component: +q at the end it points to.
        sign = 1.0 if float(earth_field_enu_t[2]) >= 0.0 else -1.0
        self.pole_strength = sign * MU0_OVER_4PI * axial_moment_am2 / length
        self._tree = cKDTree(base[:, :2]) if len(base) else None
        self._near: np.ndarray = np.zeros(0, dtype=int)
        self._near_centre = np.full(2, np.inf)

    def field_at(self, point_m: np.ndarray) -> np.ndarray:
        """Field (3,) at one point from the posts around it."""
        point = np.asarray(point_m, dtype=float)
        if self._tree is None or self.pole_strength == 0.0:
            return np.zeros(3)
        # The posts within reach of a neighbourhood, refreshed when the point has moved on.
        if math.hypot(point[0] - self._near_centre[0], point[1] - self._near_centre[1]) > (
            0.25 * self.reach_m
        ):
            self._near = np.asarray(
                self._tree.query_ball_point(point[:2], 1.25 * self.reach_m), dtype=int
            )
            self._near_centre = point[:2].copy()
        if len(self._near) == 0:
            return np.zeros(3)
        return _poles_field(point, self.top_m, self.bottom_m, self._near, self.pole_strength)


@numba.njit(cache=True, nogil=True)
def _poles_field(
    point_m: np.ndarray,
    top_m: np.ndarray,
    bottom_m: np.ndarray,
    near: np.ndarray,
    pole_strength: float,
) -> np.ndarray:
    """The pole pairs' field at one point: the pole model's sum over the ``near`` posts.

    One loop where NumPy made a dozen (K, 3) temporaries per IMU sample, to the bit what they
    gave: the norm sums ``(x^2 + y^2) + z^2``, the cube is libm's ``pow``, the posts add in
    order.
    """
    total = np.zeros(3)
    for k in range(len(near)):
        post = near[k]
        t0, t1, t2 = (
            point_m[0] - top_m[post, 0],
            point_m[1] - top_m[post, 1],
            point_m[2] - top_m[post, 2],
        )
        b0 = point_m[0] - bottom_m[post, 0]
        b1 = point_m[1] - bottom_m[post, 1]
        b2 = point_m[2] - bottom_m[post, 2]
        top_cubed = math.pow(math.sqrt((t0 * t0 + t1 * t1) + t2 * t2), 3.0)
        bottom_cubed = math.pow(math.sqrt((b0 * b0 + b1 * b1) + b2 * b2), 3.0)
        terms = (
            t0 / top_cubed - b0 / bottom_cubed,
            t1 / top_cubed - b1 / bottom_cubed,
            t2 / top_cubed - b2 / bottom_cubed,
        )
        for i in range(3):
            total[i] = terms[i] if k == 0 else total[i] + terms[i]
    return pole_strength * total
