"""Inertial navigation alone: exact on perfect data, drifting on a real IMU, beaten by aiding."""

from __future__ import annotations

import numpy as np
import pytest

from nav_stack import registry
from nav_stack.geometry import quat_from_euler, yaw_of
from nav_stack.localization.ins_only import InsOnlyLocalizer
from nav_stack.messages import Extrinsics, FixQuality, GnssFix, ImuSample, NavContext
from orchard_sim.config import Scenario
from orchard_sim.harness.nav_setup import ground_truth_message, nav_context
from orchard_sim.harness.run import simulate
from orchard_sim.harness.session import Session, start_pose
from orchard_sim.robot.drive import Twist
from orchard_sim.world import make_layout

MOUNT = Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
CONTEXT = NavContext((34.3, 108.07, 450.0), np.array([3e-5, 0.0, -4e-5]), MOUNT, MOUNT)


def test_strapdown_on_perfect_imu_data_follows_a_circle() -> None:
    # 1 m/s on a 5 m circle (0.2 rad/s), level: the body feels the centripetal 0.2 m/s² to
    # its left and gravity's reaction up.
    speed, rate, rate_hz = 1.0, 0.2, 200.0
    ins = InsOnlyLocalizer(CONTEXT, drop_repeated_readings=False)  # noise-free: all repeat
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
    ins = InsOnlyLocalizer(CONTEXT, alignment_s=0.5, drop_repeated_readings=False)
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
    # Measured (seeds 0-2): INS alone 24-81 m RMS; KISS-ICP + INS and SIFT-ICP + INS below.
    # RTK comes and goes under the canopy (each run's own path sees its own sky: the LiDAR
    # carried 1-71 % of the runs); whichever it is, the filter is never lost or dead
    # reckoning once aligned (lost 3.6 %: the receiver's first seconds). The same code on
    # another machine (a fresh install; other CPU paths in Embree and BLAS) gives another
    # closed loop: SIFT-ICP + INS (with voxel centroids) on seed 2 28 cm RMS there, 0.78 m
    # along the row at the end, so it stopped 0.78 m short of the 24 m path (completion
    # 0.968): the bound is 0.95.
    for localizer in ("kiss_icp_ins", "sift_icp_ins"):
        lidar = simulate(dense_canopy(seed, localizer)).metrics
        assert lidar["completion"].value > 0.95, localizer
        assert lidar["loc_mode_lost_fraction"].value < 0.05, localizer
        assert lidar["loc_mode_dead_reckoning_fraction"].value < 0.02, localizer
        assert lidar["loc_ate_horizontal_rmse"].value < 0.4, localizer
        assert ins["loc_ate_horizontal_rmse"].value > 50 * lidar["loc_ate_horizontal_rmse"].value
        # The stated covariance holds the errors (horizontal NEES 2 when right; measured,
        # seeds 0-2, 2026-12-22: KISS-ICP + INS 2.2 / 1.2 / 3.5, ATE 4.9 / 7.3 / 5.8 cm;
        # SIFT-ICP + INS 1.2 / 1.7 / 2.9, ATE 9.1 / 6.1 / 13.8 cm. SIFT-ICP + INS was 3.0 /
        # 3.0 / 4.4 and 17 / 23 / 16 cm while it thinned its sweeps to voxel centroids).
        assert lidar["loc_nees"].value < 4.0, localizer
        # Not yet never misleading (measured, 2026-12-22): KISS-ICP + INS seed 2, 3.8 %
        # (back in rtk, the receiver's fixed solutions under the canopy 8-9 cm off while it
        # reports 0.9 cm, multipath its SD leaves out; open in issue 17's note). SIFT-ICP +
        # INS 0 on seeds 0-2 (seed 0 was 2.5 % with voxel centroids: 0.45 m off stating
        # 0.12 m for 4 s).
        assert lidar["loc_misleading_fraction"].value < (
            0.05 if localizer == "kiss_icp_ins" else 0.005
        ), localizer


def moving_start_stream(seed: int) -> tuple[NavContext, list, list]:
    """Sensor messages of a robot that has been driving straight down an alley at 0.8 m/s
    for 3 s when the stream starts (the first 3 s are dropped), and the true poses."""
    scenario = Scenario.model_validate(
        {
            "seed": seed,
            "orchard": {"n_rows": 3, "trees_per_row": 8, "canopy": {"porosity": 1.0}},
            "route": {"alleys": [0]},
            "realism": {
                "profile": "field",
                "gnss": {"time_to_first_fix_s": 0.0, "rtk_convergence_s": 0.0},
            },
        }
    )
    layout = make_layout(scenario.orchard, np.random.default_rng(seed))
    session = Session(scenario, layout, start_pose(layout, scenario))
    messages, truth = [], []
    try:
        for _ in range(500):  # 10 s
            messages += [d.reading for d in session.step(Twist(0.8, 0.0))]
            truth.append(ground_truth_message(session.sim.state))
        context = nav_context(scenario, session.sim.model, None)
    finally:
        session.close()
    return context, [m for m in messages if m.stamp_s >= 3.0], truth


@pytest.mark.parametrize("localizer", ["gnss_ins_ekf", "sift_icp_ins"])
def test_a_robot_that_is_already_moving_aligns_and_localises(localizer: str) -> None:
    for seed in (0, 1):
        context, messages, truth = moving_start_stream(seed)
        filter_ = registry.create("localizer", localizer, context)
        aligned_at = None
        for message in messages:
            filter_.update(message)
            if aligned_at is None and filter_.estimate() is not None:
                aligned_at = message.stamp_s
        estimate = filter_.estimate()
        assert aligned_at is not None and estimate is not None
        end = min(truth, key=lambda t: abs(t.stamp_s - estimate.stamp_s))
        error_m = np.hypot(*(estimate.position_m - end.position_m)[:2])
        yaw_error = np.degrees(abs(yaw_of(estimate.quat_wxyz) - yaw_of(end.quat_wxyz)))
        # A metre of track at 0.8 m/s and the next fix: aligned within 1.5 s of the start
        # (measured 1.4 s). 5.6 s later (measured, seeds 0 and 1): gnss_ins_ekf 3.3-3.9 cm and
        # 0.10-0.15 deg; sift_icp_ins 1.8-3.2 cm and 0.73-0.90 deg (no wheel speeds: its
        # gyro bias, unknown at an alignment in motion, settles more slowly).
        assert aligned_at < 3.0 + 1.5
        assert error_m < 0.1 and yaw_error < 2.0
