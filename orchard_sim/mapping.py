"""Building prior maps: drive the mapping route, NDT-map it, keep the trellis, score the map.

``orchard-sim map SCENARIO --out maps/NAME`` and :func:`build_map` drive the scenario's route
(down the alleys, U-turns at the ends) with the GNSS/INS stack, while an
:class:`~nav_stack.mapping.ndt_mapping.NdtMapper` rides along on the same messages. The
folder gets ``raw.pcd`` (the NDT map), ``trellis.pcd`` (the trellis reference map, what
localisation uses), ``metadata.json`` and ``map_metrics.json`` (the map's accuracy, scored
as the study did, against the truth).

A run whose localizer needs a prior map and names none gets one from :func:`cached_map`:
built once per orchard (a hash of the orchard, robot, LiDAR, route and seed) under
``$ORCHARD_SIM_CACHE`` (default ``~/.cache/orchard-sim/maps``), so a sweep maps once.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from nav_stack.mapping.ndt_mapping import NdtMapper
from nav_stack.mapping.pcd import write_metadata, write_pcd
from nav_stack.mapping.trellis import TrellisFilter, ground_height, trellis_map
from nav_stack.planning.vector_map import VectorMap
from orchard_sim.config import Scenario
from orchard_sim.scoring.metrics import Metric
from orchard_sim.world.layout import OrchardLayout, PlantedOrchard

MAP_FILES = ("raw.pcd", "trellis.pcd", "metadata.json", "map_metrics.json")


@dataclass(frozen=True)
class MapResult:
    """What a mapping run produced."""

    folder: Path
    raw_points: int
    trellis_points: int
    metrics: dict[str, Metric]


def row_lines(vector_map: VectorMap) -> list[np.ndarray]:
    """The tree rows' lines as the map gives them: each alley's centre-line ± its half width."""
    lines = []
    for alley in range(vector_map.n_alleys):
        lanes = vector_map.alley_lanes(alley, True)
        xy, _ = vector_map.lane_polyline(lanes)
        heading = np.append(vector_map.dt_dir_rad[lanes], vector_map.dt_dir_rad[lanes[-1]])
        left = np.column_stack([-np.sin(heading), np.cos(heading)])
        lw = np.append(vector_map.dt_lw_m[lanes], vector_map.dt_lw_m[lanes[-1]])
        rw = np.append(vector_map.dt_rw_m[lanes], vector_map.dt_rw_m[lanes[-1]])
        lines += [xy + lw[:, None] * left, xy - rw[:, None] * left]
    return lines


MAPPING_SPEED_MPS = 1.0
"""The mapping route is driven at this speed, whatever the speed of the runs that use the map
(the study mapped once and ran its speed test on that map)."""


def mapping_scenario(scenario: Scenario) -> Scenario:
    """The scenario as driven for mapping: on the GNSS/INS stack, LiDAR on, mapping speed."""
    nav = scenario.nav.model_copy(
        update={"localizer": "gnss_ins_ekf", "localizer_params": {}, "map_path": None}
    )
    lidar = scenario.sensors.lidar.model_copy(update={"enabled": True})
    sensors = scenario.sensors.model_copy(update={"lidar": lidar})
    robot = scenario.robot.model_copy(update={"speed_mps": MAPPING_SPEED_MPS})
    return scenario.model_copy(update={"nav": nav, "sensors": sensors, "robot": robot})


def build_map(scenario: Scenario, out_dir: str | Path) -> MapResult:
    """Drive the mapping route, build raw and trellis maps, score them; write ``out_dir``."""
    from orchard_sim.navigation import NavStack
    from orchard_sim.run import simulate

    drive = mapping_scenario(scenario)
    holder: dict[str, NdtMapper] = {}

    def make_mapper(nav: NavStack) -> NdtMapper:
        holder["mapper"] = NdtMapper(nav.context)
        return holder["mapper"]

    result = simulate(drive, observers=[make_mapper])
    layout = result.layout
    mapper = holder["mapper"]
    raw = mapper.georeferenced_points()
    trellis = trellis_map(raw, row_lines(result.nav.vector_map), TrellisFilter())
    metrics = map_metrics(trellis, raw, layout)
    metrics["mapping_score_mean"] = Metric(
        float(np.mean(mapper.scores)) if mapper.scores else float("nan"),
        "",
        "mean NDT score of the scan-to-map matches while mapping",
    )
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        write_pcd(staging / "raw.pcd", raw)
        write_pcd(staging / "trellis.pcd", trellis)
        gnss = drive.sensors.gnss
        write_metadata(
            staging / "metadata.json",
            {
                "scenario": scenario.name,
                "seed": scenario.seed,
                "frame": "survey ENU (the map frame of the vector map)",
                "geodetic_origin": [
                    gnss.origin_latitude_deg,
                    gnss.origin_longitude_deg,
                    gnss.origin_height_m,
                ],
                "map_voxel_m": mapper.map_voxel_m,
                "ndt_voxel_m": mapper.voxel_m,
                "raw_points": len(raw),
                "trellis_points": len(trellis),
                "scans": len(mapper.poses),
                "hash": map_hash(scenario),
            },
        )
        payload = {
            k: {"value": m.value, "unit": m.unit, "description": m.description}
            for k, m in metrics.items()
        }
        (staging / "map_metrics.json").write_text(json.dumps(payload, indent=2) + "\n")
        if out.exists():
            shutil.rmtree(out)
        staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return MapResult(out, len(raw), len(trellis), metrics)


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
    import trimesh

    from orchard_sim.world.geometry import GeomCategory
    from orchard_sim.world.mesh import static_mesh

    if len(points_m) == 0:
        return float("nan")
    scene = static_mesh(layout)
    keep = scene.face_category != int(GeomCategory.GROUND)
    mesh = trimesh.Trimesh(scene.mesh.vertices, scene.mesh.faces[keep], process=False)
    samples, _ = trimesh.sample.sample_surface(mesh, 400_000, seed=0)
    d, _ = cKDTree(samples).query(points_m)
    return float(np.sqrt(np.mean(d**2)))


def map_hash(scenario: Scenario) -> str:
    """What the map depends on: orchard, robot (at the mapping speed), LiDAR, route, seed."""
    key = {
        "orchard": scenario.orchard.model_dump(mode="json"),
        "robot": mapping_scenario(scenario).robot.model_dump(mode="json"),
        "lidar": scenario.sensors.lidar.model_dump(mode="json"),
        "route": scenario.route.model_dump(mode="json"),
        "seed": scenario.seed,
        "version": 1,
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def cache_dir() -> Path:
    """Where built maps are kept."""
    return Path(
        os.environ.get("ORCHARD_SIM_CACHE", Path.home() / ".cache" / "orchard-sim" / "maps")
    )


def cached_map(scenario: Scenario) -> tuple[Path, bool]:
    """The trellis map of the scenario's orchard, built now if not cached; (path, built).

    Safe when several processes of a sweep want the same map at once: each builds into its
    own folder and renames it into place; the first rename wins and the others use it.
    """
    folder = cache_dir() / map_hash(scenario)
    if all((folder / f).exists() for f in MAP_FILES):
        return folder / "trellis.pcd", False
    folder.parent.mkdir(parents=True, exist_ok=True)
    mine = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent)) / "map"
    try:
        build_map(scenario, mine)
        try:
            mine.rename(folder)
        except OSError:
            if not all((folder / f).exists() for f in MAP_FILES):
                raise
    finally:
        shutil.rmtree(mine.parent, ignore_errors=True)
    return folder / "trellis.pcd", True
