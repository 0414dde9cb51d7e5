"""Inertial navigation alone: exact on perfect data, drifting on a real IMU, beaten by aiding."""

from __future__ import annotations

import numpy as np
import pytest

from nav_stack.geometry import quat_from_euler
from nav_stack.localization.ins_only import InsOnlyLocalizer
from nav_stack.messages import Extrinsics, FixQuality, GnssFix, ImuSample, NavContext
from orchard_sim.config import Scenario
from orchard_sim.harness.run import simulate

MOUNT = Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
CONTEXT = NavContext((34.3, 108.07, 450.0), np.array([3e-5, 0.0, -4e-5]), MOUNT, MOUNT)


def test_strapdown_on_perfect_imu_data_follows_a_circle() -> None:
    # 1 m/s on a 5 m circle (0.2 rad/s), level: the body feels the centripetal 0.2 m/s² to
    # its left and gravity's reaction up.
    speed, rate, rate_hz = 1.0, 0.2, 200.0
    ins = InsOnlyLocalizer(CONTEXT)
    ins.aligned, ins.stamp_s = True, 0.0
    ins.p, ins.v, ins.q = np.zeros(3), np.array([speed, 0.0, 0.0]), quat_from_euler(0, 0, 0)
    force = np.array([0.0, speed * rate, 9.81])
    for k in range(1, int(10 * rate_hz) + 1):
        ins.update(ImuSample(k / rate_hz, force, np.array([0.0, 0.0, rate]), np.zeros(3)))
    radius, t = speed / rate, 10.0
    expected = np.array([radius * np.sin(rate * t), radius * (1 - np.cos(rate * t)), 0.0])
    # First-order integration at 200 Hz: millimetres over 10 m of arc.
    np.testing.assert_allclose(ins.p, expected, atol=0.01)
    assert ins.estimate().yaw_rad == pytest.approx(rate * t, abs=1e-9)


def test_after_alignment_ins_only_takes_no_fix() -> None:
    ins = InsOnlyLocalizer(CONTEXT, alignment_s=0.5)
    still = np.array([0.0, 0.0, 9.81])
    for k in range(200):
        ins.update(ImuSample(k * 0.005, still, np.zeros(3), np.array([3e-5, 0.0, -4e-5])))
    fix = GnssFix(1.0, 34.3, 108.07, 450.0, FixQuality.RTK_FIXED, 20, np.full(3, 0.01))
    ins.update(fix)
    assert ins.aligned and ins.mode == "dead_reckoning"
    moved = GnssFix(1.1, 34.30001, 108.07, 450.0, FixQuality.RTK_FIXED, 20, np.full(3, 0.01))
    ins.update(moved)  # 1.1 m north: not taken
    assert np.linalg.norm(ins.p[:2]) < 1e-6 and ins.accepted_fixes == 0


def field_run(seed: int, localizer: str, canopy: dict, duration_s: float) -> Scenario:
    """Down alley 0 of a small orchard under field realism, RTK from power-on."""
    return Scenario.model_validate(
        {
            "seed": seed,
            "orchard": {"n_rows": 3, "trees_per_row": 8, "canopy": canopy},
            "route": {"alleys": [0]},
            "nav": {"localizer": localizer},
            "sim": {"max_duration_s": duration_s},
            "realism": {
                "profile": "field",
                "gnss": {"time_to_first_fix_s": 0.0, "rtk_convergence_s": 0.0},
            },
        }
    )


def open_sky(seed: int, localizer: str) -> Scenario:
    """No LiDAR, leaves that block no satellite."""
    scenario = field_run(seed, localizer, {"porosity": 1.0}, 40.0)
    lidar = scenario.sensors.lidar.model_copy(update={"enabled": False})
    return scenario.model_copy(
        update={"sensors": scenario.sensors.model_copy(update={"lidar": lidar})}
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ins_alone_drifts_far_beyond_the_aided_filter(seed: int) -> None:
    ins = simulate(open_sky(seed, "ins_only")).metrics
    aided = simulate(open_sky(seed, "gnss_ins_ekf")).metrics
    # Measured (seeds 0-2, field IMU): INS alone 17-58 m RMS within 40 s, lost 89 % of the
    # run; aided 2-4 cm.
    assert aided["loc_ate_horizontal_rmse"].value < 0.1
    assert ins["loc_ate_horizontal_rmse"].value > 5 * aided["loc_ate_horizontal_rmse"].value


def dense_canopy(seed: int, localizer: str) -> Scenario:
    canopy = {"clusters_per_m": 5.0, "cluster_radius_m": 0.4, "porosity": 0.15}
    return field_run(seed, localizer, canopy, 45.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lidar_odometry_bounds_the_inertial_drift_under_the_canopy(seed: int) -> None:
    ins = simulate(dense_canopy(seed, "ins_only")).metrics
    # Measured (seeds 0-2): INS alone 24-81 m RMS; KISS-ICP + INS 4.8-13.2 cm, SIFT-ICP + INS
    # 7.5-23.3 cm, with the LiDAR carrying 14-74 % of the run (RTK the rest, once aligned);
    # SIFT-ICP + INS completes 98.4 % of seed 1's route in the 45 s.
    for localizer in ("kiss_icp_ins", "sift_icp_ins"):
        lidar = simulate(dense_canopy(seed, localizer)).metrics
        assert lidar["completion"].value > 0.97, localizer
        assert lidar["loc_mode_lidar_fraction"].value > 0.1, localizer  # RTK gone for stretches
        assert lidar["loc_ate_horizontal_rmse"].value < 0.4, localizer
        assert ins["loc_ate_horizontal_rmse"].value > 50 * lidar["loc_ate_horizontal_rmse"].value
