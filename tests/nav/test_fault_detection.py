"""Localizers that know when they are wrong: scheduled faults in the closed loop.

Each run schedules faults (``faults:``) and checks what the localizer said about them: the
time it took to leave its mode (detect), how long its estimates were outside their own
99.9 % region while it claimed a mode (misleading), the largest error meanwhile (silent),
and that the robot finished without touching anything.
"""

from __future__ import annotations

from typing import Any

import pytest

from orchard_sim.harness.run import simulate
from tests.nav.test_ins import dense_canopy, field_run, open_sky


def _with_faults(scenario: Any, *faults: dict[str, Any]) -> Any:
    return scenario.model_validate({**scenario.model_dump(), "faults": list(faults)})


@pytest.mark.parametrize("seed", [0, 1])
def test_the_ekf_says_so_at_once_when_gnss_goes_and_when_it_is_moved(seed: int) -> None:
    scenario = _with_faults(
        open_sky(seed, "gnss_ins_ekf"),
        {"kind": "gnss_outage", "start_s": 2.0, "duration_s": 3.0},
        {"kind": "imu_spike", "start_s": 17.0, "accel_mps2": [20.0, 0.0, 0.0]},
        {"kind": "kidnap", "start_s": 20.0, "offset_m": [1.5, 0.0]},
    )
    m = simulate(scenario).metrics
    assert m["collisions"].value == 0
    # The outage: the first fix without a solution ends the mode rtk (a fix every 0.1 s);
    # dead reckoning states a sigma that covers its drift.
    assert m["fault0_gnss_outage_detect_s"].value < 0.15
    # At most one fix interval (seed 1, measured 0.10 s: the first RTK fixed fix after 12 s
    # of float ones moved the estimate 0.1 of its 0.25 m and the stated SD fell from the
    # float fixes' correlated 0.27 m to 2 cm at once; open in issue 17's note).
    assert m["fault0_gnss_outage_misleading_s"].value <= 0.11
    # The receiver's time to fix again (seed 0: 6.6 s; seed 1: 11.8 s), and on seed 1 what
    # follows the misleading fix: the next fixed fixes are refused for 1 s, then taken with
    # the disagreement stated for reopen_doubt_s (10 s), and the spike and the kidnap come
    # before the doubt has faded (measured 11.6 / 26.1 s). Folding the float fixes'
    # correlated error into P at the change to fixed made seed 1 recover in 11.8 s and never
    # mislead, but tripled the open-sky ATE of test_closed_loop (seed 0: 1.4 to 7.3 cm: it
    # jumped onto the first fixed fixes after float ones, which are the receiver's worst).
    assert m["fault0_gnss_outage_recover_s"].value < 30.0
    # A 2 g knock on the accelerometer for 0.1 s is replaced, not integrated.
    assert m["fault1_imu_spike_misleading_s"].value == 0.0
    assert m["fault1_imu_spike_silent_error"].value == 0.0
    # The kidnap: invisible until the next fix, which the gate refuses; from then on the
    # stated covariance covers the disagreement until the filter takes the fixes again.
    assert m["fault2_kidnap_detect_s"].value < 0.25
    assert m["fault2_kidnap_misleading_s"].value <= 0.15
    # (Not recovered before the route ends: the filter cannot tell the move from a wrong fix
    # its receiver keeps, and states the disagreement for reopen_doubt_s after taking the
    # fixes again; scenarios/ci/faults_gnss_ins_ekf.yaml measures 11 s.)
    assert m["loc_misleading_fraction"].value < 0.01


@pytest.mark.parametrize("localizer", ["kiss_icp_ins", "sift_icp_ins"])
def test_lidar_odometry_says_so_when_the_lidar_goes_dark(localizer: str) -> None:
    # GNSS gone, so that the LiDAR carries the filter; then the LiDAR goes dark for 4 s and
    # the IMU alone carries it (its sigma growing), until sweeps return.
    scenario = _with_faults(
        dense_canopy(0, localizer),
        {"kind": "gnss_outage", "start_s": 8.0, "duration_s": 20.0},
        {"kind": "lidar_blackout", "start_s": 14.0, "duration_s": 4.0},
    )
    m = simulate(scenario).metrics
    assert m["collisions"].value == 0
    # Measured (seed 0, both): mode dead_reckoning 0.4 s in (the filter takes 0.5 s
    # without a registration as none), never misleading; KISS-ICP + INS 22 cm off at the
    # end of the blackout with 44 cm stated. (SIFT-ICP + INS was misleading 1.7 s, 1.66 m,
    # while it thinned sweeps to voxel centroids: see voxel_first_points.)
    assert m["fault1_lidar_blackout_detect_s"].value < 1.0
    assert m["fault1_lidar_blackout_misleading_s"].value == 0.0
    assert m["fault1_lidar_blackout_silent_error"].value == 0.0
    assert m["fault1_lidar_blackout_recover_s"].value < 2.0


def test_ndt_only_says_dead_reckoning_when_the_lidar_goes_dark() -> None:
    # NDT on the prior map without GNSS after the start: a 4 s blackout leaves it the
    # odometry, and it says so. Measured (seed 0): dead_reckoning 0.26 s in, never
    # misleading, matching again 0.02 s after the sweeps return.
    scenario = _with_faults(
        dense_canopy(0, "ndt_only"), {"kind": "lidar_blackout", "start_s": 14.0, "duration_s": 4.0}
    )
    m = simulate(scenario).metrics
    assert m["collisions"].value == 0 and m["completion"].value > 0.999
    assert m["fault0_lidar_blackout_detect_s"].value < 0.5
    assert m["fault0_lidar_blackout_misleading_s"].value == 0.0
    assert m["fault0_lidar_blackout_silent_error"].value < 0.1
    assert m["fault0_lidar_blackout_recover_s"].value < 1.0


def test_the_factor_graph_leaves_rtk_and_lidar_when_they_go_and_drives_on_after() -> None:
    # lio_sam_gnss in the open: GNSS gone for 5 s, later the LiDAR for 3 s. Measured (seed
    # 0): rtk left at the first fix without RTK, 0.02 s into the outage (1.9 s while the
    # mode waited for gnss_timeout_s to pass), dead_reckoning 0.4 s into the blackout,
    # never misleading. Before
    # the graph's consider terms counted from its last GNSS factor, the odometry-scale term
    # grew with all the distance driven: 0.42 m stated under RTK after the blackout, the
    # controller stood still for 45 % of the run and the route was not finished.
    scenario = _with_faults(
        field_run(0, "lio_sam_gnss", {"porosity": 1.0}, 40.0),
        {"kind": "gnss_outage", "start_s": 8.0, "duration_s": 5.0},
        {"kind": "lidar_blackout", "start_s": 20.0, "duration_s": 3.0},
    )
    m = simulate(scenario).metrics
    assert m["collisions"].value == 0 and m["completion"].value > 0.999
    assert m["control_hold_fraction"].value < 0.05
    assert m["fault0_gnss_outage_detect_s"].value < 0.3
    assert m["fault1_lidar_blackout_detect_s"].value < 1.0
    assert m["loc_misleading_fraction"].value == 0.0
    assert m["loc_nees"].value < 4.0
