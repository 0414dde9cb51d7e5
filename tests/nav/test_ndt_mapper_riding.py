"""An NDT mapper riding a mapping drive reads the drive's own GNSS/INS filter
(:func:`orchard_sim.harness.prior_map.riding_ndt_mapper`): the same map as with its own."""

from __future__ import annotations

import numpy as np

from nav_stack.mapping.ndt_mapping import NdtMapper
from orchard_sim.config import Scenario
from orchard_sim.harness.closed_loop import drive_closed_loop
from orchard_sim.harness.prior_map import mapping_scenario, riding_ndt_mapper


def test_a_mapper_on_the_drives_filter_maps_what_one_on_its_own_maps() -> None:
    scenario = mapping_scenario(
        Scenario.model_validate(
            {
                "seed": 3,
                "orchard": {"n_rows": 3, "trees_per_row": 12},
                "route": {"alleys": [0]},
                "sensors": {"camera": {"enabled": False}},
                "sim": {"max_duration_s": 25.0},
                "realism": {"profile": "field", "gnss": {"time_to_first_fix_s": 0.0}},
            }
        )
    )
    mappers: dict[str, NdtMapper] = {}

    def own(nav):  # type: ignore[no-untyped-def]
        mappers["own"] = NdtMapper(nav.context)
        return mappers["own"]

    def shared(nav):  # type: ignore[no-untyped-def]
        mappers["shared"] = riding_ndt_mapper(nav, scenario)
        return mappers["shared"]

    result = drive_closed_loop(scenario, observers=[shared, own])
    alone, riding = mappers["own"], mappers["shared"]
    assert riding.ekf is result.nav.localizer and not riding.feeds_ekf
    assert alone.ekf is not result.nav.localizer and alone.feeds_ekf
    assert len(riding.poses) > 100  # it mapped: 10 Hz sweeps over most of the 25 s
    assert len(riding.poses) == len(alone.poses)
    for (t_a, p_a, q_a), (t_b, p_b, q_b) in zip(alone.poses, riding.poses, strict=True):
        assert t_a == t_b
        np.testing.assert_array_equal(p_a, p_b)
        np.testing.assert_array_equal(q_a, q_b)
    assert alone.scores == riding.scores
    np.testing.assert_array_equal(alone.georeferenced_points(), riding.georeferenced_points())
