"""SIFT-ICP, the ICP study's coarse-to-fine registration: keypoints, FPFH, SAC-IA, then ICP.

1. 3D SIFT keypoints of both clouds and their FPFH descriptors
   (:mod:`nav_stack.registration.features`).
2. Sample-consensus initial alignment (SAC-IA; Rusu et al. 2009, PCL's
   ``SampleConsensusInitialAlignment``): draw samples of source keypoints at least
   ``min_sample_distance_m`` apart, pair each with one of its ``k_similar`` nearest target
   keypoints in descriptor space, fit the motion of the pairs, and score it by the Huber
   penalty of every moved source keypoint's distance to its nearest target keypoint (PCL's
   ``HuberPenalty``: ``e^2 / 2`` within ``huber_m``, ``huber_m (e - huber_m / 2)`` beyond: the
   study's Huber-type error, its equation 7). All samples are drawn and scored at once.
3. Point-to-point ICP (:func:`nav_stack.registration.icp.icp`) on the whole clouds from the
   coarse alignment.

Two departures from PCL, both because an orchard repeats itself every tree spacing:

- The ``refine_top`` best motions by keypoint penalty are scored again on the dense clouds
  (the same Huber penalty over a subsample of the source points against the whole target),
  and the best of those is refined. Keypoints alone score motions a tree spacing apart
  nearly alike; the dense clouds do not (measured on C16 scans 4 m apart: 31-40 % of points
  within 10 cm of the target at the true motion, 3-13 % one tree off).
- Levelled clouds (roll and pitch taken out by the IMU, as the study does) are sampled in
  pairs, not triples: two points fix a motion about z, so a sample with both pairs right
  is drawn far more often than one with three.

From a guess far off (scans many frames apart, large turns) ICP alone falls into the
nearest local minimum, which in a row is the true motion shifted by whole trees; the
keypoints' descriptors do not depend on the guess.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from nav_stack.localization.ndt import voxel_first_indices
from nav_stack.registration.features import fpfh, normals, sift_keypoints
from nav_stack.registration.icp import Registration, icp, rigid_fits, yaw_fits
from nav_stack.registration.kernels import nearest_distances


def huber_penalty(distance_m: np.ndarray, huber_m: float) -> np.ndarray:
    """PCL's ``HuberPenalty`` of distances."""
    inside = distance_m <= huber_m
    return np.where(inside, 0.5 * distance_m**2, huber_m * (distance_m - 0.5 * huber_m))


@dataclass(frozen=True)
class Features:
    """A cloud's keypoints (M, 3) and their FPFH descriptors (M, 33)."""

    keypoints_m: np.ndarray
    descriptors: np.ndarray


def features(
    points_m: np.ndarray,
    voxel_m: float = 0.2,
    normal_radius_m: float = 0.4,
    feature_radius_m: float = 1.5,
) -> Features:
    """SIFT keypoints of a cloud and their FPFH descriptors.

    Both are computed on the cloud thinned to one point per ``voxel_m`` cube (SIFT's first
    octave starts at that scale anyway, and FPFH's cost grows with the neighbours in its
    radius).
    """
    cloud = points_m[voxel_first_indices(points_m, voxel_m)]
    keys = sift_keypoints(cloud, min_scale_m=voxel_m)
    tree = cKDTree(cloud)
    normal = normals(cloud, normal_radius_m, tree)
    return Features(cloud[keys], fpfh(cloud, normal, feature_radius_m, at=keys, tree=tree))


@dataclass(frozen=True)
class CoarseAlignment:
    """SAC-IA's result.

    Attributes:
        rotation: (3, 3) the best motion's rotation.
        translation_m: (3,) its translation.
        penalty: Its mean Huber penalty over the dense source subsample (m^2).
        samples: Samples drawn.
    """

    rotation: np.ndarray
    translation_m: np.ndarray
    penalty: float
    samples: int


def sac_ia(
    source: Features,
    target: Features,
    rng: np.random.Generator,
    source_points_m: np.ndarray,
    target_tree: cKDTree,
    samples: int = 1000,
    k_similar: int = 5,
    min_sample_distance_m: float = 1.0,
    huber_m: float = 0.1,
    refine_top: int = 50,
    dense_points: int = 600,
    scored_keypoints: int = 150,
    levelled: bool = False,
) -> CoarseAlignment | None:
    """Sample-consensus initial alignment of the source's keypoints onto the target's.

    Args:
        source: The source cloud's features.
        target: The target cloud's features.
        rng: Draws the samples.
        source_points_m: The whole source cloud (the dense re-scoring).
        target_tree: A k-d tree of the whole target cloud.
        samples: Samples drawn.
        k_similar: Each sampled keypoint is paired with one of its ``k_similar`` nearest
            target keypoints in descriptor space, drawn uniformly.
        min_sample_distance_m: A sample's keypoints are at least this far apart.
        huber_m: The Huber penalty's threshold.
        refine_top: Motions re-scored on the dense clouds (module docstring).
        scored_keypoints: At most this many source keypoints (evenly spread) score a
            motion in the first stage.
        dense_points: Source points (a fixed subsample) the dense score uses.
        levelled: The clouds are levelled: motions about z only, from pairs of keypoints.

    Returns:
        The best motion, or None when either cloud has too few keypoints.
    """
    m = 2 if levelled else 3
    n_source, n_target = len(source.keypoints_m), len(target.keypoints_m)
    if n_source < m or n_target < m:
        return None
    k = min(k_similar, n_target)
    _, similar = cKDTree(target.descriptors).query(source.descriptors, k=k)
    similar = np.asarray(similar).reshape(n_source, k)
    # Draw a few candidates per sample and keep the samples whose points are spread.
    picked = rng.integers(0, n_source, (2 * samples, m))
    points = source.keypoints_m[picked]  # (2S, m, 3); a repeated index is not spread
    gaps = np.linalg.norm(points[:, :, None] - points[:, None, :], axis=-1)
    spread = (gaps + np.eye(m) * 1e9).min(axis=(1, 2)) >= min_sample_distance_m
    picked = picked[spread][:samples]
    if len(picked) == 0:
        return None
    partners = similar[picked, rng.integers(0, k, picked.shape)]
    fit = yaw_fits if levelled else rigid_fits
    rotations, translations = fit(source.keypoints_m[picked], target.keypoints_m[partners])
    # PCL's score: the Huber penalty of every moved source keypoint to its nearest target one.
    scored = source.keypoints_m[:: max(1, n_source // scored_keypoints)]
    moved = np.einsum("hij,nj->hni", rotations, scored) + translations[:, None]
    distance = nearest_distances(moved.reshape(-1, 3), target.keypoints_m)
    keypoint_penalty = huber_penalty(distance, huber_m).reshape(len(picked), -1).sum(axis=1)
    top = np.argsort(keypoint_penalty, kind="stable")[:refine_top]
    # Dense re-scoring of the best few over a fixed, evenly spread source subsample.
    step = max(1, len(source_points_m) // dense_points)
    dense = source_points_m[::step]
    moved_dense = np.einsum("hij,nj->hni", rotations[top], dense) + translations[top, None]
    distance, _ = target_tree.query(moved_dense.reshape(-1, 3), distance_upper_bound=1.0)
    distance = np.minimum(distance, 1.0)
    dense_penalty = huber_penalty(distance, huber_m).reshape(len(top), -1).mean(axis=1)
    best = top[int(np.argmin(dense_penalty))]
    return CoarseAlignment(
        rotations[best], translations[best], float(dense_penalty.min()), len(picked)
    )


def sift_icp(
    source_m: np.ndarray,
    target_m: np.ndarray,
    rng: np.random.Generator,
    source_features: Features | None = None,
    target_features: Features | None = None,
    target_tree: cKDTree | None = None,
    levelled: bool = False,
    max_correspondence_m: float = 0.5,
) -> tuple[Registration, CoarseAlignment | None]:
    """Coarse-to-fine registration of ``source_m`` onto ``target_m`` (module docstring).

    Features (and the target's k-d tree) computed before can be passed in: a scan registered
    against the one before it computes its own once.

    Returns:
        ICP's registration from the coarse alignment (from the identity when SAC-IA had no
        keypoints to work with), and the coarse alignment itself.
    """
    source_features = features(source_m) if source_features is None else source_features
    target_features = features(target_m) if target_features is None else target_features
    tree = cKDTree(target_m) if target_tree is None else target_tree
    coarse = sac_ia(source_features, target_features, rng, source_m, tree, levelled=levelled)
    fine = icp(
        source_m,
        target_m,
        None if coarse is None else coarse.rotation,
        None if coarse is None else coarse.translation_m,
        max_correspondence_m=max_correspondence_m,
        target_tree=tree,
        levelled=levelled,
    )
    return fine, coarse
