"""Pose-graph maps (``orchard-sim map --method``): LIO-SAM graphs riding a mapping drive, their
keyframe sweeps laid at the optimised poses; with tags the map is where the orchard is, and a
row driven again the same way closes the loop correctly."""

from __future__ import annotations

import numpy as np
import pytest

from nav_stack import registry
from nav_stack.geometry import quat_to_matrix
from nav_stack.localization.lio_sam import LioSam
from nav_stack.mapping.trellis import TrellisFilter, row_lines, trellis_map
from orchard_sim.config import Scenario
from orchard_sim.harness.closed_loop import drive_closed_loop
from orchard_sim.harness.prior_map import mapping_scenario
from orchard_sim.scoring.map_accuracy import map_metrics
from orchard_sim.sim.truth import GroundTruth


def revisit(seed: int) -> Scenario:
    """Down alley 0, up alley 1 and down alley 0 again (the same way: a loop) of a 3 x 12
    orchard with tags at 0.8 m, the left camera on them, under field realism."""
    return Scenario.model_validate(
        {
            "seed": seed,
            "orchard": {"n_rows": 3, "trees_per_row": 12, "tags": {"height_m": 0.8}},
            "route": {"alleys": [0, 1, 0]},
            "sensors": {"camera": {"enabled": True, "mount": "left", "rate_hz": 5.0}},
            "sim": {"max_duration_s": 300.0},
            "realism": {
                "profile": "field",
                "gnss": {"time_to_first_fix_s": 0.0, "rtk_convergence_s": 0.0},
            },
        }
    )


def _pose_at(truth: GroundTruth, t_s: float) -> np.ndarray:
    i = int(np.clip(np.searchsorted(truth.time_s, t_s), 0, len(truth.time_s) - 1))
    pose = np.eye(4)
    pose[:3, :3] = quat_to_matrix(truth.quat_wxyz[i])
    pose[:3, 3] = truth.position_m[i]
    return pose


@pytest.fixture(scope="module", params=[0, 1])
def drive(request: pytest.FixtureRequest) -> tuple[GroundTruth, dict[str, LioSam], dict]:
    """:func:`map_drive` of the seed, shared by the tests."""
    return map_drive(request.param)


def map_drive(seed: int) -> tuple[GroundTruth, dict[str, LioSam], dict]:
    """One mapping drive of :func:`revisit`, both graphs riding it; their maps' metrics."""
    riders: dict[str, LioSam] = {}

    def ride(name: str):  # type: ignore[no-untyped-def]
        def make(nav):  # type: ignore[no-untyped-def]
            riders[name] = registry.create("localizer", name, nav.context, {})
            return riders[name]

        return make

    scenario = mapping_scenario(revisit(seed))
    result = drive_closed_loop(scenario, observers=[ride("april_lio_sam"), ride("lio_sam")])
    rows = row_lines(result.nav.vector_map)
    metrics = {}
    for name, graph in riders.items():
        raw = graph.keyframe_map()
        metrics[name] = map_metrics(trellis_map(raw, rows, TrellisFilter()), raw, result.layout)
    return result.truth, riders, metrics


def test_tags_put_the_map_where_the_orchard_is(drive) -> None:  # type: ignore[no-untyped-def]
    # Measured, seeds 0 / 1: with tags 100 / 94 % of the trunks found, 4.7 / 5.2 and 8.3 /
    # 7.1 cm X / Y at the seven reference trunks; lio_sam alone 24 / 33 and 16 / 28 cm (the
    # magnetometer's heading turns its whole map) and 17 / 47 % of the trunks found.
    _, _, metrics = drive
    tags, alone = metrics["april_lio_sam"], metrics["lio_sam"]
    assert tags["map_trunks_matched_fraction"].value > 0.9
    assert tags["map_ref7_x_rmse"].value < 0.15 and tags["map_ref7_y_rmse"].value < 0.1
    tags_ref7 = np.hypot(tags["map_ref7_x_rmse"].value, tags["map_ref7_y_rmse"].value)
    alone_ref7 = np.hypot(alone["map_ref7_x_rmse"].value, alone["map_ref7_y_rmse"].value)
    assert alone_ref7 > 1.5 * tags_ref7


def test_a_row_driven_again_the_same_way_closes_the_loop_correctly(drive) -> None:  # type: ignore[no-untyped-def]
    # Measured, seeds 0 / 1 (2026-12-24): 28-36 closures each, 0.9-1.1 cm off the true
    # relative pose (median), 3.8 cm at most. Closures across a row (alley 1 onto alley 0,
    # refused by the heading rule) were 12 cm off: the LiDAR sees the other half of every
    # trunk. With the loop ICP stopped at 30 iterations a lio_sam that had drifted 1.5 m
    # along the row (the mapping drive of another EKF) closed none.
    truth, riders, _ = drive
    for graph in riders.values():
        assert graph.loop_closures >= 3
        errors_m = []
        for k, j, measured in graph.loops:
            true = np.linalg.inv(_pose_at(truth, graph.keyframe_stamps_s[k])) @ _pose_at(
                truth, graph.keyframe_stamps_s[j]
            )
            errors_m.append(float(np.linalg.norm((np.linalg.inv(true) @ measured)[:2, 3])))
        assert np.median(errors_m) < 0.05
