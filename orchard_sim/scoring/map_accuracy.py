"""The accuracy of a prior map against the truth, scored as the NDT study did.

Trunk and post clusters found in the trellis map are matched to the true trunks; distances
between neighbouring trunks along (nominal 3 m) and across (6 m) the rows are compared with
the true ones (mean, SD, max error, coefficient of variation); and the RMS distance of the
map's points to the true geometry (everything but the ground) says how sharp the map is.
"""

from __future__ import annotations

import itertools

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from nav_stack.geometry import rotation_fit_2d
from nav_stack.mapping.trellis import ground_height
from orchard_sim.scoring.metrics import Metric
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.layout import OrchardLayout, PlantedOrchard
from orchard_sim.world.mesh import static_mesh


def reference_points(
    trellis_m: np.ndarray, ground_m: np.ndarray, low_m: float = 0.3, high_m: float = 0.55
) -> np.ndarray:
    """Trunk and post centres found in a trellis map: clusters of points below the canopy.

    ``ground_m`` is a cloud that shows the ground (the raw map): heights are above it. The
    band stops at 0.55 m: leaf clusters on leaders that fork at 0.8 m hang down to ~0.6 m.
    """
    height = trellis_m[:, 2] - ground_height(trellis_m, 2.0, ground_m)
    band = trellis_m[(height >= low_m) & (height <= high_m)]
    if len(band) < 3:
        return np.zeros((0, 2))
    pairs = cKDTree(band[:, :2]).query_pairs(0.15, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(band),) * 2)
    n, labels = connected_components(graph, directed=False)
    counts = np.bincount(labels, minlength=n)
    centres = np.stack([np.bincount(labels, band[:, k], n) for k in range(2)], 1) / counts[:, None]
    return centres[counts >= 4]


def map_metrics(
    trellis_m: np.ndarray, raw_m: np.ndarray, layout: OrchardLayout
) -> dict[str, Metric]:
    """The study's map accuracy, against the truth.

    Distances between trunks along (nominal 3 m) and across (6 m) rows, measured between the
    clusters found in the map and between the true trunks; and the RMS distance of the map
    points to the true geometry.
    """
    found = reference_points(trellis_m, raw_m)
    out: dict[str, Metric] = {
        "map_points": Metric(float(len(trellis_m)), "count", "points in the trellis map"),
        "map_reference_points": Metric(float(len(found)), "count", "trunk/post clusters found"),
    }
    truth = layout.tree_base_xyz_m[:, :2]
    planted = layout.planted
    matched = np.full(len(truth), -1)
    if len(found):
        d, idx = cKDTree(found).query(truth)
        matched = np.where(d < 0.3, idx, -1)
    out["map_trunks_matched_fraction"] = Metric(
        float(np.mean(matched >= 0)), "fraction", "true trunks with a cluster within 0.3 m"
    )
    out.update(_georeferencing(truth, found, matched))
    out.update(_position_errors(truth, found, matched))
    for name, pairs, nominal in (
        ("along", _pairs_along(planted), 3.0),
        ("across", _pairs_across(planted), 6.0),
    ):
        pairs = [(a, b) for a, b in pairs if matched[a] >= 0 and matched[b] >= 0]
        if not pairs:
            continue
        a, b = np.array(pairs).T
        d_true = np.linalg.norm(truth[a] - truth[b], axis=1)
        d_map = np.linalg.norm(found[matched[a]] - found[matched[b]], axis=1)
        err = np.abs(d_map - d_true)
        out[f"map_{name}_error_mean"] = Metric(
            float(err.mean()), "m", f"|map - true| distance, {name} rows (nominal {nominal:g} m)"
        )
        out[f"map_{name}_error_sd"] = Metric(float(err.std()), "m", "SD of the same")
        out[f"map_{name}_error_max"] = Metric(float(err.max()), "m", "max of the same")
        out[f"map_{name}_cv"] = Metric(
            float(100 * d_map.std() / d_map.mean()),
            "%",
            f"coefficient of variation of the map's {name}-row distances",
        )
        out[f"map_{name}_pairs"] = Metric(float(len(err)), "count", f"pairs measured {name} rows")
    out["map_rmse"] = Metric(
        _distance_to_truth(trellis_m, layout),
        "m",
        "RMS distance of map points to the true trunks, posts, wires and canopy",
    )
    return out


REFERENCE_POSITIONS = 7
"""Reference positions of the tag study's map-accuracy test (it measured seven)."""


def _position_errors(
    truth_xy_m: np.ndarray, found_xy_m: np.ndarray, matched: np.ndarray
) -> dict[str, Metric]:
    """Where the map puts the trunks, per axis of the map frame (no fit: absolute).

    Over every matched trunk (a cluster within 0.3 m), and at :data:`REFERENCE_POSITIONS`
    reference trunks spread evenly through the orchard's trunks in planting order (row by
    row), as the tag study measured its map at seven reference positions: there the nearest
    cluster within half a tree spacing (1.5 m) counts, so that a smeared map is measured by
    how far off it is rather than left out.
    """
    out: dict[str, Metric] = {}
    ok = np.flatnonzero(matched >= 0)
    if len(ok):
        error = found_xy_m[matched[ok]] - truth_xy_m[ok]
        for k, axis in enumerate(("x", "y")):
            out[f"map_trunk_{axis}_rmse"] = Metric(
                float(np.sqrt(np.mean(error[:, k] ** 2))),
                "m",
                f"RMS {axis} error (map frame) of the matched trunk clusters against the truth",
            )
    if len(found_xy_m) and len(truth_xy_m) >= REFERENCE_POSITIONS:
        refs = truth_xy_m[np.linspace(0, len(truth_xy_m) - 1, REFERENCE_POSITIONS).astype(int)]
        d, nearest = cKDTree(found_xy_m).query(refs)
        near = d <= 1.5
        out["map_ref7_found"] = Metric(
            float(near.sum()), "count", "reference trunks with a cluster within 1.5 m"
        )
        if near.any():
            error = found_xy_m[nearest[near]] - refs[near]
            for k, axis in enumerate(("x", "y")):
                out[f"map_ref7_{axis}_rmse"] = Metric(
                    float(np.sqrt(np.mean(error[:, k] ** 2))),
                    "m",
                    f"RMS {axis} error at {REFERENCE_POSITIONS} reference trunks (the tag "
                    "study's seven reference positions): the nearest cluster within 1.5 m",
                )
    return out


def _georeferencing(
    truth_xy_m: np.ndarray, found_xy_m: np.ndarray, matched: np.ndarray
) -> dict[str, Metric]:
    """How the map as a whole sits in the survey frame.

    The rigid fit of the matched clusters to their true trunks. A localizer that matches the
    map inherits it (a map turned by ``yaw`` puts the estimate ``d * yaw`` to the side at
    ``d`` from the fit's centre).
    """
    ok = matched >= 0
    if ok.sum() < 3:
        return {}
    true_xy, map_xy = truth_xy_m[ok], found_xy_m[matched[ok]]
    rotation = rotation_fit_2d(true_xy, map_xy)
    offset = map_xy.mean(0) - true_xy.mean(0)
    return {
        "map_georef_yaw_deg": Metric(
            abs(float(np.degrees(np.arctan2(rotation[1, 0], rotation[0, 0])))),
            "deg",
            "|rotation about z| of the map against the survey frame (rigid fit of the trunk "
            "clusters to the true trunks)",
        ),
        "map_georef_offset_m": Metric(
            float(np.linalg.norm(offset)),
            "m",
            "horizontal offset of the map at the centre of the matched trunks (same fit)",
        ),
    }


def _pairs_along(planted: PlantedOrchard) -> list[tuple[int, int]]:
    pairs = []
    for row in np.unique(planted.tree_row):
        idx = np.flatnonzero(planted.tree_row == row)
        idx = idx[np.argsort(planted.tree_index[idx])]
        for a, b in itertools.pairwise(idx):
            if planted.tree_index[b] - planted.tree_index[a] == 1:
                pairs.append((int(a), int(b)))
    return pairs


def _pairs_across(planted: PlantedOrchard) -> list[tuple[int, int]]:
    key = {
        (int(r), int(i)): k
        for k, (r, i) in enumerate(zip(planted.tree_row, planted.tree_index, strict=True))
    }
    return [(k, key[(r + 1, i)]) for (r, i), k in key.items() if (r + 1, i) in key]


def _distance_to_truth(points_m: np.ndarray, layout: OrchardLayout) -> float:
    if len(points_m) == 0:
        return float("nan")
    scene = static_mesh(layout)
    keep = scene.face_category != int(GeomCategory.GROUND)
    mesh = trimesh.Trimesh(scene.mesh.vertices, scene.mesh.faces[keep], process=False)
    samples, _ = trimesh.sample.sample_surface(mesh, 400_000, seed=0)
    d, _ = cKDTree(samples).query(points_m)
    return float(np.sqrt(np.mean(d**2)))
