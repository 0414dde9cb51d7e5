"""Point-to-point ICP (Besl and McKay, 1992), the ICP study's baseline registration.

Each iteration pairs every source point with its nearest target point (a SciPy k-d tree on
the target, built once), drops pairs farther apart than ``max_correspondence_m``, and solves
the rigid motion that best lays the pairs onto each other in the least-squares sense (Arun,
Huang and Blostein 1987: the SVD of the cross-covariance, never a reflection). It has
converged when an iteration moves the estimate less than ``tolerance_m`` (and
``tolerance_rad``), or, if ``relative_mse_tolerance`` is set, when the pairs' mean squared
distance improves by less than that fraction of itself (Besl and McKay's rule; PCL's
euclidean fitness epsilon, relative); it gives up after ``max_iterations`` or when too few
pairs are left. From a poor initial guess it converges to the nearest local minimum, which
is why the study puts a coarse alignment in front of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class Registration:
    """A registration's result: ``target ≈ rotation @ source + translation_m``.

    Attributes:
        rotation: (3, 3) rotation of the source onto the target.
        translation_m: (3,) translation after the rotation.
        iterations: Iterations run.
        residual_m: RMS distance of the last iteration's pairs, after the motion.
        inlier_fraction: Share of the source points paired in the last iteration.
        converged: True when it stopped on the tolerances, not on the iteration limit or
            for want of pairs.
    """

    rotation: np.ndarray
    translation_m: np.ndarray
    iterations: int
    residual_m: float
    inlier_fraction: float
    converged: bool

    def transform(self, points_m: np.ndarray) -> np.ndarray:
        """``points_m`` (N, 3) moved by the registration."""
        return points_m @ self.rotation.T + self.translation_m


def rigid_fit(source_m: np.ndarray, target_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and translation minimising ``sum |R s + t - q|^2`` over pairs (N >= 3, 3).

    Arun, Huang and Blostein (1987): the SVD of the centred cross-covariance, the smallest
    singular direction flipped when the best orthogonal matrix would be a reflection.
    """
    rotation, translation = rigid_fits(source_m[None], target_m[None])
    return rotation[0], translation[0]


def yaw_fit(source_m: np.ndarray, target_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The best rotation about z and translation for pairs of levelled clouds (4 DOF)."""
    rotation, translation = yaw_fits(source_m[None], target_m[None])
    return rotation[0], translation[0]


def yaw_fits(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best rotations (H, 3, 3) about z and translations (H, 3) of H samples of pairs (H, m, 3)."""
    s_mean, t_mean = source.mean(axis=1), target.mean(axis=1)
    s, t = source - s_mean[:, None], target - t_mean[:, None]
    # 2D Procrustes: the angle of sum(s x t) against sum(s . t).
    cross = np.sum(s[..., 0] * t[..., 1] - s[..., 1] * t[..., 0], axis=1)
    dot = np.sum(s[..., 0] * t[..., 0] + s[..., 1] * t[..., 1], axis=1)
    yaw = np.arctan2(cross, dot)
    c, n = np.cos(yaw), np.sin(yaw)
    rotation = np.zeros((len(yaw), 3, 3))
    rotation[:, 0, 0], rotation[:, 0, 1], rotation[:, 1, 0], rotation[:, 1, 1] = c, -n, n, c
    rotation[:, 2, 2] = 1.0
    return rotation, t_mean - np.einsum("hij,hj->hi", rotation, s_mean)


def rigid_fits(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best rotations and translations of H samples of pairs (Arun's SVD, batched)."""
    s_mean, t_mean = source.mean(axis=1), target.mean(axis=1)
    covariance = np.einsum("hmi,hmj->hij", source - s_mean[:, None], target - t_mean[:, None])
    u, _, vt = np.linalg.svd(covariance)
    v, ut = np.swapaxes(vt, 1, 2), np.swapaxes(u, 1, 2)
    flip = np.broadcast_to(np.eye(3), (len(source), 3, 3)).copy()
    flip[:, 2, 2] = np.sign(np.linalg.det(v @ ut))
    rotation = v @ flip @ ut
    return rotation, t_mean - np.einsum("hij,hj->hi", rotation, s_mean)


def icp(
    source_m: np.ndarray,
    target_m: np.ndarray,
    initial_rotation: np.ndarray | None = None,
    initial_translation_m: np.ndarray | None = None,
    max_iterations: int = 50,
    max_correspondence_m: float = 1.0,
    tolerance_m: float = 1e-4,
    tolerance_rad: float = 1e-5,
    relative_mse_tolerance: float = 0.0,
    target_tree: cKDTree | None = None,
    levelled: bool = False,
) -> Registration:
    """Register ``source_m`` (N, 3) onto ``target_m`` (M, 3) by point-to-point ICP.

    Args:
        source_m: The cloud to move.
        target_m: The cloud it is laid onto.
        initial_rotation: The guess to start from (identity).
        initial_translation_m: Its translation (zero).
        max_iterations: Iteration limit.
        max_correspondence_m: Pairs farther apart than this are not used.
        tolerance_m: Stop when an iteration moves the estimate by less than this ...
        tolerance_rad: ... and turns it by less than this;
        relative_mse_tolerance: or when the pairs' mean squared distance falls by less than
            this fraction of itself from one iteration to the next (0, the default, turns
            the rule off: at 1e-3 ICP stops in 3-18 iterations instead of 20-50, and
            ``sift_icp_ins``'s sweep-to-sweep odometry, which wants the last millimetres,
            drifts up to 3.7x more under a dense canopy: 19.6 / 11.7 / 36.4 cm ATE against
            11.6 / 12.1 / 9.8 cm on seeds 0-2).
        target_tree: A k-d tree of ``target_m`` built before (to register many sources
            onto one target).
        levelled: Both clouds are levelled (roll and pitch taken out, e.g. by the IMU's
            attitude, as the ICP study does): each step turns about z only (4 DOF). A
            16-line scan constrains pitch poorly (its rings are far apart), so a 6-DOF
            fit tilts by a few tenths of a degree where the IMU knows better.
    """
    rotation = np.eye(3) if initial_rotation is None else np.array(initial_rotation, float)
    translation = (
        np.zeros(3) if initial_translation_m is None else np.array(initial_translation_m, float)
    )
    tree = cKDTree(target_m) if target_tree is None else target_tree
    residual, inliers, converged = np.inf, 0.0, False
    previous_mse = np.inf
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (the count is reported)
        moved = source_m @ rotation.T + translation
        distance, index = tree.query(moved, distance_upper_bound=max_correspondence_m)
        paired = np.isfinite(distance)
        inliers = float(np.mean(paired)) if len(paired) else 0.0
        if paired.sum() < 3:
            break
        fit = yaw_fit if levelled else rigid_fit
        step_r, step_t = fit(moved[paired], target_m[index[paired]])
        rotation, translation = step_r @ rotation, step_r @ translation + step_t
        after = moved[paired] @ step_r.T + step_t - target_m[index[paired]]
        mse = float(np.mean(np.sum(after**2, axis=1)))
        residual = float(np.sqrt(mse))
        angle = np.arccos(np.clip(0.5 * (np.trace(step_r) - 1.0), -1.0, 1.0))
        if np.linalg.norm(step_t) < tolerance_m and angle < tolerance_rad:
            converged = True
            break
        # The fitness rule compares like with like: the same pairs are rarely kept from one
        # iteration to the next, so the MSE is of the pairs after each step.
        if abs(previous_mse - mse) < relative_mse_tolerance * mse:
            converged = True
            break
        previous_mse = mse
    return Registration(rotation, translation, iterations, residual, inliers, converged)
