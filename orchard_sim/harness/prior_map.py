"""Prior maps: drive the mapping route, NDT-map it, keep the trellis, score the map.

``orchard-sim map SCENARIO --out maps/NAME`` and :func:`build_map` drive the scenario's route
(down the alleys, U-turns at the ends) with the GNSS/INS stack, while an
:class:`~nav_stack.mapping.ndt_mapping.NdtMapper` rides along on the same messages. The
folder gets ``raw.pcd`` (the NDT map), ``trellis.pcd`` (the trellis reference map, what
localisation uses), ``metadata.json`` and ``map_metrics.json`` (the map's accuracy, scored
as the study did, against the truth: :mod:`orchard_sim.scoring.map_accuracy`).

``--method`` picks the mapper. ``ndt`` (the default, the NDT study's): scan-to-map NDT,
georeferenced to RTK at the end with a 3 s smoothing of the residuals. The pose-graph
methods (issue 13) ride a LIO-SAM graph along instead (:mod:`nav_stack.localization.lio_sam`:
``lio_sam`` without GNSS, ``lio_sam_gnss`` with RTK factors, ``april_lio_sam`` with tag
factors, which needs the camera), and the map is every keyframe's sweep at its optimised
pose (:meth:`~nav_stack.localization.lio_sam.LioSam.keyframe_map`), in the frame the graph
started in at the RTK alignment. Either map goes through the same trellis filter and is
scored the same way.

A run whose localizer needs a prior map and names none gets one from :func:`prior_map_for`
before its nav stack is built: built once per mapping drive (a hash of everything the drive
and the mapper depend on: :func:`map_hash`) under ``$ORCHARD_SIM_CACHE`` (default
``~/.cache/orchard-sim/maps``), so a
sweep maps once.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nav_stack import registry
from nav_stack.atomic_io import atomic_folder
from nav_stack.localization.gnss_ins_ekf import GnssInsEkf
from nav_stack.localization.lio_sam import LioSam
from nav_stack.mapping.ndt_mapping import MAPPER_VERSION, NdtMapper
from nav_stack.mapping.pcd import write_metadata, write_pcd
from nav_stack.mapping.trellis import TrellisFilter, row_lines, trellis_map
from orchard_sim.config import Scenario, ScenarioError
from orchard_sim.harness.closed_loop import drive_closed_loop
from orchard_sim.harness.nav_setup import NavStack, needs_prior_map
from orchard_sim.scoring.map_accuracy import map_metrics
from orchard_sim.scoring.metrics import Metric, write_metrics
from orchard_sim.sensors.gnss import site_origin
from orchard_sim.world.layout import OrchardLayout

MAP_FILES = ("raw.pcd", "trellis.pcd", "metadata.json", "map_metrics.json")


@dataclass(frozen=True)
class MapResult:
    """What a mapping run produced."""

    folder: Path
    raw_points: int
    trellis_points: int
    metrics: dict[str, Metric]


MAPPING_SPEED_MPS = 1.0
"""The mapping route is driven at this speed, whatever the speed of the runs that use the map
(the study mapped once and ran its speed test on that map)."""


def mapping_scenario(scenario: Scenario) -> Scenario:
    """The scenario as driven for mapping: on the GNSS/INS stack, LiDAR on, mapping speed.

    Under ``realism.mapping_day`` the drive is the next day of the robot's work: its own sky,
    turn-on biases and noise, in the same orchard with the same robot. The orchard is mapped
    as it was before ``realism.orchard_changes``, and without the run's ``faults``.
    """
    nav = scenario.nav.model_copy(
        update={"localizer": "gnss_ins_ekf", "localizer_params": {}, "map_path": None}
    )
    lidar = scenario.sensors.lidar.model_copy(update={"enabled": True})
    sensors = scenario.sensors.model_copy(update={"lidar": lidar})
    robot = scenario.robot.model_copy(update={"speed_mps": MAPPING_SPEED_MPS})
    realism = scenario.realism
    if realism.on("mapping_day"):
        realism = realism.model_copy(update={"day": realism.day + 1})
    if realism.on("orchard_changes"):
        unchanged = realism.orchard_changes.model_copy(update={"enabled": False})
        realism = realism.model_copy(update={"orchard_changes": unchanged})
    return scenario.model_copy(
        update={
            "nav": nav,
            "sensors": sensors,
            "robot": robot,
            "realism": realism,
            "faults": (),  # the map was made on a day without them
        }
    )


def riding_ndt_mapper(nav: NavStack, drive: Scenario) -> NdtMapper:
    """An NDT mapper to ride along the mapping ``drive`` of ``nav``.

    The drive's localizer is the GNSS/INS filter the mapper would run beside it (the
    :func:`mapping_scenario`'s ``gnss_ins_ekf`` with its default parameters, on the same
    context, fed every message just before the riders): the mapper reads that one rather
    than running a second, identical filter (the same map to the bit, ~1/10 of the drive's
    wall time less).
    """
    localizer = nav.localizer
    shared = type(localizer) is GnssInsEkf and not drive.nav.localizer_params
    return NdtMapper(nav.context, ekf=localizer if shared else None)


MAPPING_METHODS = ("ndt", "lio_sam", "lio_sam_gnss", "april_lio_sam", "april_lio_sam_gnss")
"""What ``orchard-sim map --method`` takes (module docstring)."""


def build_map(scenario: Scenario, out_dir: str | Path, method: str = "ndt") -> MapResult:
    """Drive the mapping route, build raw and trellis maps, score them; write ``out_dir``.

    Raises:
        ScenarioError: An unknown ``method``, or a tag method without the camera.
    """
    return build_maps(scenario, {method: Path(out_dir)})[method]


def build_maps(scenario: Scenario, out_dirs: dict[str, Path]) -> dict[str, MapResult]:
    """One mapping drive, one mapper per method riding along: a map folder per method.

    The drive does not depend on its riders, so each map is the one a drive of its own would
    give (the same messages), for the cost of one drive.

    Raises:
        ScenarioError: An unknown method, or a tag method without the camera.
    """
    drive = mapping_scenario(scenario)
    for method in out_dirs:
        if method not in MAPPING_METHODS:
            raise ScenarioError(f"--method = {method!r}: not one of {', '.join(MAPPING_METHODS)}")
        if method.startswith("april") and not drive.sensors.camera.enabled:
            raise ScenarioError(
                f"sensors.camera.enabled = false: --method {method} maps with the tags it sees"
            )
    mappers: dict[str, NdtMapper | LioSam] = {}

    def rider(method: str) -> Callable[[NavStack], NdtMapper | LioSam]:
        def make(nav: NavStack) -> NdtMapper | LioSam:
            if method == "ndt":
                mappers[method] = riding_ndt_mapper(nav, drive)
            else:
                mappers[method] = registry.create("localizer", method, nav.context, {})
            return mappers[method]

        return make

    result = drive_closed_loop(drive, observers=[rider(m) for m in out_dirs])
    rows = row_lines(result.nav.vector_map)
    return {
        method: _write_map(scenario, drive, mappers[method], method, rows, result.layout, out)
        for method, out in out_dirs.items()
    }


def _write_map(
    scenario: Scenario,
    drive: Scenario,
    mapper: NdtMapper | LioSam,
    method: str,
    rows: list[np.ndarray],
    layout: OrchardLayout,
    out: Path,
) -> MapResult:
    """A mapper's raw and trellis maps, scored, into the map folder ``out``."""
    details: dict[str, object] = {"method": method}
    if isinstance(mapper, NdtMapper):
        raw = mapper.georeferenced_points()
        scans = len(mapper.poses)
        details.update({"map_voxel_m": mapper.map_voxel_m, "ndt_voxel_m": mapper.voxel_m})
    else:
        raw = mapper.keyframe_map()
        scans = mapper.keyframes + 1
        details.update(
            {
                "map_voxel_m": mapper.map_voxel_m,
                "loop_closures": mapper.loop_closures,
                "loop_attempts": mapper.loop_attempts,
            }
        )
    trellis = trellis_map(raw, rows, TrellisFilter())
    metrics = map_metrics(trellis, raw, layout)
    if isinstance(mapper, NdtMapper):
        metrics["mapping_score_mean"] = Metric(
            float(np.mean(mapper.scores)) if mapper.scores else float("nan"),
            "",
            "mean NDT score of the scan-to-map matches while mapping",
        )
    else:
        metrics["mapping_loop_closures"] = Metric(
            float(mapper.loop_closures), "count", "loop closures added to the pose graph"
        )
    with atomic_folder(out) as staging:
        write_pcd(staging / "raw.pcd", raw)
        write_pcd(staging / "trellis.pcd", trellis)
        write_metadata(
            staging / "metadata.json",
            {
                "scenario": scenario.name,
                "seed": scenario.seed,
                "frame": "survey ENU (the map frame of the vector map)",
                "geodetic_origin": list(site_origin(drive.sensors.gnss)),
                **details,
                "raw_points": len(raw),
                "trellis_points": len(trellis),
                "scans": scans,
                "hash": map_hash(scenario),
            },
        )
        write_metrics(metrics, staging / "map_metrics.json")
    return MapResult(out, len(raw), len(trellis), metrics)


def map_hash(scenario: Scenario) -> str:
    """What the map depends on: the whole mapping drive and the mapper's code version.

    Every field of :func:`mapping_scenario` but the name and the bag section (orchard, robot
    at the mapping speed, every sensor, realism, route, the planner and controller that drive
    it, the seed) and :data:`~nav_stack.mapping.ndt_mapping.MAPPER_VERSION`.
    """
    drive = mapping_scenario(scenario).model_dump(mode="json")
    drive.pop("name")
    drive.pop("bag")  # how a run is recorded changes nothing on the drive
    key = {
        "drive": drive,
        "mapper": MAPPER_VERSION,
        "version": 3,  # 3: the whole mapping drive; 2: the C16's own firing times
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


def prior_map_for(scenario: Scenario) -> tuple[str | None, str | None]:
    """The prior map a run of ``scenario`` needs, built first if it is not cached.

    Returns:
        The map's path (None when no component needs one, or the scenario names its own) and
        a note for the user saying whether it was built or found in the cache.
    """
    if not needs_prior_map(scenario):
        return None, None
    path, built = cached_map(scenario)
    how = "built" if built else "using"
    why = "mapping route driven first" if built else "cached"
    return str(path), f"{how} the prior map {path} ({why})"
