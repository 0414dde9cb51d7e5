"""NDT mapping and RTK-initialised NDT localisation in the closed loop, under a dense canopy."""

from __future__ import annotations

import json

import numpy as np
import pytest

from orchard_sim.config import Scenario
from orchard_sim.harness.prior_map import cached_map
from orchard_sim.harness.run import simulate

ORCHARD = {
    "n_rows": 3,
    "trees_per_row": 8,
    "missing_tree_probability": 0.0,
    "canopy": {"clusters_per_m": 5.0, "cluster_radius_m": 0.4, "porosity": 0.15},
    "tree": {"height_m": 3.5},
}
SEEDS = (0, 1)


def scenario(seed: int, localizer: str) -> Scenario:
    return Scenario.model_validate(
        {
            "seed": seed,
            "orchard": ORCHARD,
            "route": {"alleys": [0]},
            # Each localizer's accuracy along the whole row: the controller drives on what it
            # says (the ideal receiver's float fixes make rtk_only state 0.6-0.7 m, where the
            # controller's stop on a doubtful estimate would hold the robot).
            "nav": {"localizer": localizer, "controller_params": {"max_position_sd_m": None}},
            "sim": {"max_duration_s": 80.0},
        }
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    cache = tmp_path_factory.mktemp("maps")
    mp = pytest.MonkeyPatch()
    mp.setenv("ORCHARD_SIM_CACHE", str(cache))
    try:
        out = {}
        for seed in SEEDS:
            ndt = simulate(scenario(seed, "ndt"))
            again = simulate(scenario(seed, "ndt_only"))
            rtk = simulate(scenario(seed, "rtk_only"))
            out[seed] = (ndt, again, rtk)
        yield out, cache
    finally:
        mp.undo()


def test_the_first_run_maps_the_orchard_and_the_next_uses_the_cached_map(runs) -> None:
    for ndt, again, _ in runs[0].values():
        assert any("built the prior map" in n for n in ndt.notes)
        assert any("using the prior map" in n and "cached" in n for n in again.notes)


def test_ndt_holds_the_study_band_under_dense_canopy(runs) -> None:
    for ndt, again, _ in runs[0].values():
        for result in (ndt, again):
            m = result.metrics
            assert m["completion"].value == pytest.approx(1.0)
            assert m["collisions"].value == 0
            assert m["loc_lateral_mean"].value < 0.05  # the study: < 5 cm
            assert m["loc_lateral_sd"].value < 0.025
            assert m["loc_heading_mean"].value < 1.0  # < 1 degree
            assert m["loc_mode_lidar_fraction"].value > 0.9
    # The study's SD < 2 cm is over its runs: measured here 2.0 / 1.0 cm (ndt, seeds 0 / 1)
    # and 2.1 / 1.0 cm (ndt_only).
    for k in (0, 1):
        assert np.mean([r[k].metrics["loc_lateral_sd"].value for r in runs[0].values()]) < 0.02


def test_ndt_states_a_covariance_its_errors_respect(runs) -> None:
    # The stated covariance (map georeferencing, match, drift since the last match) against
    # the errors: NEES of the horizontal position 2 when right; never over-confident here.
    for results in runs[0].values():
        for result in results:
            m = result.metrics
            assert m["loc_nees"].value < 4.0
            assert m["loc_misleading_fraction"].value < 0.01


def test_ndt_says_so_when_the_lidar_goes_dark_and_when_it_is_moved(runs, monkeypatch) -> None:
    # The LiDAR blacked out for 5 s, then the robot lifted 3 m forward: one tree spacing,
    # where NDT matches the next trees as well as these (a periodic row).
    _, cache = runs
    monkeypatch.setenv("ORCHARD_SIM_CACHE", str(cache))  # the map the first run built
    faults = [
        {"kind": "lidar_blackout", "start_s": 6.0, "duration_s": 5.0},
        {"kind": "kidnap", "start_s": 16.0, "offset_m": [3.0, 0.0]},
    ]
    plain = scenario(0, "ndt")
    result = simulate(plain.model_validate({**plain.model_dump(), "faults": faults}))
    assert not any("built" in n for n in result.notes)
    m = result.metrics
    assert m["collisions"].value == 0
    assert m["completion"].value > 0.95
    # Without sweeps for 0.35 s it says dead_reckoning; its sigma grows with the distance.
    assert m["fault0_lidar_blackout_detect_s"].value < 0.5
    assert m["fault0_lidar_blackout_silent_error"].value < 0.3
    # RTK fixes it cannot explain for 0.5 s move it onto them; the next match takes it up.
    # Under this canopy the receiver is mostly float after the kidnap: a float fix's stated
    # 0.4-0.5 m (0.9 m as believed) cannot tell 3 m apart at 99.9 %, and the one fixed fix
    # after the move is alone. Measured: detected 5.9 s after the move, misleading 3.9 s,
    # 3.06 m at worst, then re-initialised onto a float fix and matched back in place.
    # (Under field realism the gate scenarios/ci/faults_ndt.yaml detects within 0.8 s.)
    assert m["fault1_kidnap_detect_s"].value < 8.0
    assert m["fault1_kidnap_misleading_s"].value < 5.0


def test_under_canopy_ndt_is_steadier_than_rtk_alone(runs) -> None:
    for ndt, _, rtk in runs[0].values():
        assert rtk.metrics["gnss_fixed_fraction"].value < 0.6  # the canopy does block the sky
        assert ndt.metrics["loc_heading_mean"].value < rtk.metrics["loc_heading_mean"].value
    # Over the seeds (measured lateral SD: ndt 2.0 / 1.0 cm, rtk_only 1.9 / 6.2 cm, seeds
    # 0 / 1: where the sky is kind, as on seed 0's path, the RTK arm is as steady as NDT).
    lateral_sd = {
        k: np.mean([r[k].metrics["loc_lateral_sd"].value for r in runs[0].values()]) for k in (0, 2)
    }
    assert lateral_sd[0] < 0.5 * lateral_sd[2]


def test_map_accuracy_is_scored_as_the_study_did(runs, monkeypatch) -> None:
    _, cache = runs
    monkeypatch.setenv("ORCHARD_SIM_CACHE", str(cache))
    for seed in SEEDS:
        path, built = cached_map(scenario(seed, "ndt"))
        assert not built  # made by the first run of the seed
        folder = path.parent
        assert sorted(p.name for p in folder.iterdir()) == [
            "map_metrics.json",
            "metadata.json",
            "raw.pcd",
            "trellis.pcd",
        ]
        m = {
            k: v["value"] for k, v in json.loads((folder / "map_metrics.json").read_text()).items()
        }
        assert m["map_points"] < json.loads((folder / "metadata.json").read_text())["raw_points"]
        assert m["map_trunks_matched_fraction"] > 0.9
        for name in ("along", "across"):
            assert m[f"map_{name}_pairs"] >= 7
            assert m[f"map_{name}_error_mean"] < 0.11  # the study: <= 11 cm
        assert m["map_rmse"] < 0.1
        assert np.isfinite(m["mapping_score_mean"])


def test_a_missing_map_path_is_refused() -> None:
    from nav_stack.messages import Extrinsics, NavContext
    from nav_stack.registry import RegistryError, create

    mount = Extrinsics(np.zeros(3), np.array([1.0, 0, 0, 0]))
    context = NavContext((34.3, 108.07, 450.0), np.zeros(3), mount, mount)
    with pytest.raises(RegistryError, match="map_path"):
        create("localizer", "ndt", context)


def test_the_map_cache_key_ignores_the_run_speed_but_not_the_orchard() -> None:
    from orchard_sim.harness.prior_map import map_hash

    base = scenario(0, "ndt")
    slow = base.model_copy(update={"robot": base.robot.model_copy(update={"speed_mps": 0.5})})
    other_seed = scenario(1, "ndt")
    denser = base.model_copy(
        update={"orchard": base.orchard.model_copy(update={"trees_per_row": 9})}
    )
    assert map_hash(base) == map_hash(slow)
    assert len({map_hash(base), map_hash(other_seed), map_hash(denser)}) == 3
