"""Field realism: each error source shows its statistical signature; the robot gets beliefs only.

Every source is measured against its own parameters, over several seeds or serials where the
claim is statistical. The ideal profile is checked to give the numbers of the code before
field realism existed (recorded from that commit).
"""

from __future__ import annotations

import dataclasses
import json

import cv2
import mujoco
import numpy as np
import pytest
import trimesh
import yaml

from nav_stack.geometry import quat_to_matrix
from nav_stack.mapping.pcd import write_pcd
from nav_stack.messages import CameraIntrinsics, Extrinsics, FixQuality
from orchard_sim.config import (
    CameraConfig,
    CameraErrorSourceConfig,
    CanopyConfig,
    GnssConfig,
    GnssErrorSourceConfig,
    GroundPatchConfig,
    ImuConfig,
    ImuErrorSourceConfig,
    LidarConfig,
    LidarErrorSourceConfig,
    OrchardConfig,
    RobotConfig,
    Scenario,
    ScenarioError,
    WheelOdometryConfig,
    WindConfig,
    scenario_from_dict,
)
from orchard_sim.harness.nav_setup import nav_context
from orchard_sim.harness.prior_map import map_hash, mapping_scenario
from orchard_sim.harness.run import run_scenario, simulate
from orchard_sim.harness.session import Session, start_pose
from orchard_sim.robot.drive import SkidSteerDrive, Twist
from orchard_sim.robot.scout import SCOUT
from orchard_sim.seeding import world_rng
from orchard_sim.sensors.calibration import robot_calibration
from orchard_sim.sensors.camera import (
    field_image,
    intrinsics_for,
    lens_maps,
    next_exposure,
    pixel_rays,
    sun_glare_dn,
)
from orchard_sim.sensors.gnss import Gnss, Sky, code_solution_bias
from orchard_sim.sensors.imu import Imu
from orchard_sim.sensors.lidar import Lidar
from orchard_sim.sensors.raycast import SceneRaycaster, coherent_pass
from orchard_sim.sensors.suite import SensorSuite, grass, site_extrinsics
from orchard_sim.sensors.wheel_odometry import WheelEncoders
from orchard_sim.sim.clock import SimClock
from orchard_sim.sim.loop import Simulation
from orchard_sim.world import make_layout
from orchard_sim.world.build import build_model
from orchard_sim.world.changes import changed_layout
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.ground import GroundPatches
from orchard_sim.world.layout import generate_layout
from orchard_sim.world.magnetics import SteelPostField
from orchard_sim.world.mesh import static_mesh
from orchard_sim.world.wind import CanopySway
from tests.conftest import small_orchard
from tests.scoring.test_map_accuracy import trunk_map
from tests.sensors.stubs import mesh_scene, still

SMALL = {
    "name": "small",
    "seed": 2,
    "orchard": {"n_rows": 3, "trees_per_row": 5},
    "route": {"alleys": [1, 0]},
}


def field(**sources: object) -> dict:
    return {"realism": {"profile": "field", **sources}}


def open_sky() -> SceneRaycaster:
    ground = trimesh.creation.box(extents=(400.0, 400.0, 0.1))
    ground.apply_translation((0.0, 0.0, -0.05))
    return SceneRaycaster(mesh_scene((ground, GeomCategory.GROUND)))


def run_gnss(gnss: Gnss, track, seconds: float, seed: int):
    rng = np.random.default_rng(seed)
    gnss.reset(rng)
    out = []
    for k in range(1, round(seconds * gnss.rate_hz) + 1):
        track.stamp_s = k / gnss.rate_hz
        out.append((gnss.measure(track, rng), gnss.last_error_enu_m.copy()))
    return out


# --------------------------------------------------------------------------------------------
# The profile and the ideal numbers
# --------------------------------------------------------------------------------------------


def test_profiles_switch_every_source_and_a_source_alone() -> None:
    ideal = Scenario()
    assert not any(ideal.realism.on(s) for s in ideal.realism.SOURCES)
    full = scenario_from_dict(field())
    assert all(full.realism.on(s) for s in full.realism.SOURCES)
    ablated = scenario_from_dict(field(gnss={"enabled": False}))
    assert not ablated.realism.on("gnss") and ablated.realism.on("imu")
    only = scenario_from_dict({"realism": {"imu": {"enabled": True}}})
    assert only.realism.on("imu") and not only.realism.on("gnss")
    with pytest.raises(ScenarioError, match=r"realism\.profile"):
        scenario_from_dict({"realism": {"profile": "lab"}})
    with pytest.raises(ScenarioError, match=r"realism\.gnss\.reported_sigma_ratio"):
        scenario_from_dict({"realism": {"gnss": {"reported_sigma_ratio": -1}}})


IDEAL_BEFORE_FIELD_REALISM = {
    # Recorded with the commit before field realism (f820882) on this scenario, and again
    # when the robot was first let come to rest before t = 0 (2026-12-22; it had been put
    # down 1 cm above the ground and rocked onto its tyres while the alignment averaged its
    # gyro: then lateral 0.0268 m, heading 0.502 deg, vertical 0.0144 m, tracking 0.0324 m,
    # RTK fixed 0.608, 47.54 s, 38.97 m). What the ideal profile simulates is otherwise the
    # same as before field realism.
    "loc_lateral_mean": 0.015118670324757007,
    "loc_heading_mean": 0.4593537961770321,
    "loc_vertical_rmse": 0.01817314992551402,
    "tracking_lateral_mean": 0.014701028041869783,
    "gnss_fixed_fraction": 0.7962184873949579,
    "duration_s": 47.7,
    "distance_driven_m": 39.0068122585523,
}


@pytest.fixture(scope="module")
def ideal_and_field_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    # The EKF's fix gate as it was when the numbers were recorded: since, it allows for the
    # consider terms of its stated covariance (issue 17), which moves where the robot drives.
    # The numbers pin the simulation's ideal profile; the rest of the nav stack's changes
    # since leave them bit for bit. The controller drove on whatever the estimate said then
    # (since, it stands still while the stated SD is above 0.5 m, as under float fixes here).
    then = {
        "nav": {
            "localizer_params": {"gate_allows_consider": False},
            "controller_params": {"max_position_sd_m": None},
        }
    }
    ideal = run_scenario(scenario_from_dict({**SMALL, **then}), out / "ideal")
    # The correction link stays up here: on a 50 s run an outage decides completion by when
    # it falls (gnss_ins_ekf then follows single fixes at their optimistic reported SD, off
    # the lane by metres: a nav-stack weakness, issue 17); the rest of the field is on.
    field_scenario = scenario_from_dict({**SMALL, **field(gnss={"link_outage_rate_per_s": 0.0})})
    fielded = run_scenario(field_scenario, out / "field")
    return out, ideal, fielded


def test_ideal_profile_gives_the_numbers_of_before(ideal_and_field_runs) -> None:
    _, ideal, _ = ideal_and_field_runs
    # Bit for bit on the machine they were recorded on; the same code on another machine (a
    # fresh install, other CPU paths in BLAS and MuJoCo) differs by up to 1.3e-9 relative
    # (measured 2026-12-17). A change to what the ideal profile simulates moves them far more.
    for name, value in IDEAL_BEFORE_FIELD_REALISM.items():
        assert ideal.metrics[name].value == pytest.approx(value, rel=1e-7, abs=1e-12), name


def test_field_realism_is_worse_than_ideal_and_the_run_still_completes(
    ideal_and_field_runs,
) -> None:
    _, ideal, fielded = ideal_and_field_runs
    assert fielded.metrics["completion"].value > 0.95
    assert fielded.metrics["collisions"].value == 0
    assert fielded.metrics["loc_ate_rmse"].value != ideal.metrics["loc_ate_rmse"].value


def test_loc_ate_rmse_is_evos_ape_on_the_tum_files(ideal_and_field_runs) -> None:
    from evo.core import metrics, sync
    from evo.tools import file_interface

    out, _, _ = ideal_and_field_runs
    for name in ("ideal", "field"):
        folder = out / name
        reference = file_interface.read_tum_trajectory_file(str(folder / "truth.tum"))
        estimate = file_interface.read_tum_trajectory_file(str(folder / "estimate.tum"))
        reference, estimate = sync.associate_trajectories(reference, estimate, max_diff=0.01)
        ape = metrics.APE(metrics.PoseRelation.translation_part)
        ape.process_data((reference, estimate))
        evo_rmse = ape.get_statistic(metrics.StatisticsType.rmse)
        ours = json.loads((folder / "metrics.json").read_text())["loc_ate_rmse"]["value"]
        # TUM files keep positions to 0.1 mm at most: the same figure to that.
        assert ours == pytest.approx(evo_rmse, abs=2e-4), name
        horizontal = json.loads((folder / "metrics.json").read_text())["loc_ate_horizontal_rmse"]
        assert horizontal["value"] <= ours + 2e-3


# --------------------------------------------------------------------------------------------
# What the robot believes
# --------------------------------------------------------------------------------------------


def test_the_nav_stack_gets_only_the_belief_side(ideal_and_field_runs) -> None:
    out, _, fielded = ideal_and_field_runs
    scenario = scenario_from_dict({**SMALL, **field()})
    calibration = robot_calibration(scenario)
    layout = make_layout(scenario.orchard, np.random.default_rng(0))
    session = Session(scenario, layout, start_pose(layout, scenario))
    try:
        model = session.sim.model
        context = nav_context(scenario, model, None)
        for name, believed in (("gnss_antenna", context.gnss_antenna), ("imu", context.imu)):
            true = site_extrinsics(model, name)
            offset = np.asarray(believed.translation_m) - true.translation_m
            assert 1e-4 < np.linalg.norm(offset) < 0.1, name
            np.testing.assert_allclose(offset, calibration.mount_errors[name].translation_m)
        true_field = np.asarray(scenario.sensors.imu.magnetic_field_enu_t)
        assert not np.allclose(context.magnetic_field_enu_t, true_field)
        messages = []
        for _ in range(60):
            messages += [d.reading for d in session.step(Twist(0.0, 0.0))]
    finally:
        session.close()
    scans = [m for m in messages if hasattr(m, "points_m")]
    wheels = [m for m in messages if hasattr(m, "ticks")]
    true_lidar = site_extrinsics(model, "lidar")
    assert scans and not np.allclose(scans[0].extrinsics.translation_m, true_lidar.translation_m)
    assert wheels and wheels[0].wheel_radius_m != SCOUT.wheel_radius_m
    written = yaml.safe_load((out / "field" / "calibration.yaml").read_text())
    assert written["wheel_radius_m"] == pytest.approx(calibration.wheel_radius_m)
    assert written["realism"] == "field"
    np.testing.assert_allclose(
        written["extrinsics"]["gnss_antenna"]["translation_m"],
        fielded.nav.context.gnss_antenna.translation_m,
    )


def test_extrinsic_errors_have_the_configured_spread_over_robots() -> None:
    offsets, angles = [], []
    for serial in range(60):
        scenario = scenario_from_dict(field(robot_serial=serial))
        for error in robot_calibration(scenario).mount_errors.values():
            offsets.append(error.translation_m)
            angles.append(np.arccos(np.clip((np.trace(error.rotation) - 1) / 2, -1, 1)))
    assert np.std(offsets) == pytest.approx(0.01, rel=0.15)
    # The angle of a rotation with 0.3 deg SD per axis: Maxwell, mean 0.3 * sqrt(8 / pi).
    assert np.degrees(np.mean(angles)) == pytest.approx(0.3 * np.sqrt(8 / np.pi), rel=0.15)
    # One robot keeps its calibration.
    a = robot_calibration(scenario_from_dict({**field(robot_serial=4), "seed": 1}))
    b = robot_calibration(scenario_from_dict({**field(robot_serial=4), "seed": 9}))
    np.testing.assert_array_equal(
        a.mount_errors["lidar"].translation_m, b.mount_errors["lidar"].translation_m
    )


def test_a_lever_arm_error_shows_in_a_turn_not_when_driving_straight() -> None:
    # The believed antenna is off by the mount error e (body frame); a fix predicted through
    # the believed lever arm differs from the true one by R(yaw) e, which turns with the robot.
    scenario = scenario_from_dict(field(robot_serial=3))
    error = robot_calibration(scenario).mount_errors["gnss_antenna"].translation_m
    yaws = np.linspace(0.0, np.pi, 7)
    world = np.array(
        [quat_to_matrix(np.array([np.cos(y / 2), 0, 0, np.sin(y / 2)])) @ error for y in yaws]
    )
    assert np.linalg.norm(world[0, :2] - world[-1, :2]) == pytest.approx(
        2 * np.linalg.norm(error[:2]), rel=1e-9
    )


def test_the_site_field_model_errs_by_the_wmm_uncertainty() -> None:
    declination = []
    for serial in range(80):
        scenario = scenario_from_dict(field(robot_serial=serial))
        calibration = robot_calibration(scenario)
        believed, true = calibration.magnetic_field_enu_t, calibration.true_magnetic_field_enu_t
        declination.append(
            np.degrees(np.arctan2(believed[0], believed[1]) - np.arctan2(true[0], true[1]))
        )
    assert np.std(declination) == pytest.approx(0.4, rel=0.2)


def test_ground_patches_cover_their_shares_and_stay_where_they_are() -> None:
    cfg = GroundPatchConfig(patch_size_m=3.0, wet_grass_fraction=0.15, bare_soil_fraction=0.2)
    patches = GroundPatches(cfg, 0.9, seed=4)
    xy = np.random.default_rng(0).uniform(-300.0, 300.0, (200_000, 2))
    friction = patches.friction_at(xy)
    assert np.mean(friction == 0.45) == pytest.approx(0.15, abs=0.01)
    assert np.mean(friction == 0.6) == pytest.approx(0.2, abs=0.01)
    assert np.mean(friction == 0.9) == pytest.approx(0.65, abs=0.01)
    # A patch is one friction throughout, the same in every call; another orchard differs.
    centre = (np.floor(xy[:50] / 3.0) + 0.5) * 3.0
    np.testing.assert_array_equal(patches.friction_at(centre + 1.2), patches.friction_at(centre))
    other = GroundPatches(cfg, 0.9, seed=5).friction_at(xy)
    assert np.mean(other != friction) > 0.3


def test_a_skid_steer_turn_depends_on_the_ground_under_the_tyres() -> None:
    # Skid-steer turns by scrubbing its tyres sideways: on wet grass the scrub resists less,
    # so the same command turns the robot further than on firm ground (the drive's effective
    # track is set for firm ground).
    start = (-14.0, 3.0, 0.0)
    layout = generate_layout(small_orchard(headland_width_m=14.0), np.random.default_rng(0))
    turned = {}
    for wet in (0.0, 1.0):
        model = build_model(layout, RobotConfig(), start)
        clock = SimClock(0.002, 50.0)
        ground = GroundPatches(
            GroundPatchConfig(wet_grass_fraction=wet, bare_soil_fraction=0.0), 0.9, seed=0
        )
        sim = Simulation(
            model,
            clock,
            SkidSteerDrive(RobotConfig(), clock.control_period_s),
            layout.terrain,
            ground=ground,
        )
        sim.reset(start)
        for _ in range(200):
            sim.step(Twist(0.0, 1.0))
        yaw = np.unwrap(sim.truth().yaw_rad())
        turned[wet] = np.degrees(yaw[-1] - yaw[0])
        assert np.all(model.geom_friction[sim._tyres, 0] == (0.45 if wet else 0.9))
    assert turned[1.0] > 1.1 * turned[0.0]


def test_a_steel_post_is_a_magnetised_rod_whose_field_falls_off_as_a_dipole() -> None:
    earth = np.array([0.0, 2.8e-5, -4.4e-5])
    posts = SteelPostField(np.zeros((1, 3)), 3.0, 0.8, 30.0, earth, reach_m=100.0)
    # Far away the two poles are a dipole of 30 A m^2 along the field's vertical (down), at
    # the rod's middle (1.1 m up): B = 1e-7 (3 (m . r) r / r^5 - m / r^3).
    moment = np.array([0.0, 0.0, -30.0])
    for far in (np.array([40.0, 10.0, 1.1]), np.array([5.0, -30.0, 20.0])):
        r = far - np.array([0.0, 0.0, 1.1])
        norm = np.linalg.norm(r)
        dipole = 1e-7 * (3.0 * (moment @ r) * r / norm**5 - moment / norm**3)
        assert np.allclose(posts.field_at(far), dipole, rtol=0.01, atol=1e-12)
    # At the magnetometer's height a metre from a post the lower pole (1.6 m away) dominates:
    # 0.36 uT, a compass error of about 0.3 deg against the Earth's 28 uT horizontal; it falls
    # to a fifth at 3 m and a twentieth at 5 m.
    near = SteelPostField(np.zeros((1, 3)), 3.0, 0.8, 30.0, earth)
    field_at = {d: near.field_at(np.array([d, 0.0, 0.5])) for d in (1.0, 3.0, 5.0)}
    strength = {d: float(np.linalg.norm(b)) for d, b in field_at.items()}
    assert 2e-7 < strength[1.0] < 5e-7
    assert strength[3.0] < 0.25 * strength[1.0] and strength[5.0] < 0.07 * strength[1.0]
    heading_error = np.degrees(np.arctan2(field_at[1.0][0], 2.8e-5))
    assert 0.1 < abs(heading_error) < 1.0


def test_the_field_imu_reads_the_posts_field_beside_the_earths() -> None:
    orchard = OrchardConfig(n_rows=3, trees_per_row=12)
    layout = generate_layout(orchard, np.random.default_rng(0))
    post = layout.post_base_xyz_m[5]
    readings = {}
    for moment in (0.0, 30.0):
        source = ImuErrorSourceConfig(post_axial_moment_am2=moment)
        scenario = scenario_from_dict(
            {"orchard": {"n_rows": 3, "trees_per_row": 12}, **field(imu=source.model_dump())}
        )
        model = build_model(layout, scenario.robot, (post[0] + 0.6, post[1], post[2]))
        session_data = mujoco.MjData(model)
        mujoco.mj_forward(model, session_data)
        suite = SensorSuite(scenario, model, session_data, layout)
        imu = next(s for s in suite.sensors if s.name == "imu")
        context = suite.context
        context.reset(0.0)
        context.stamp_s = 0.005
        readings[moment] = imu.measure(context, np.random.default_rng(3)).magnetic_field_t
    disturbance = np.linalg.norm(readings[30.0] - readings[0.0])
    # 0.6 m from a post: a few tenths of a microtesla.
    assert 1e-7 < disturbance < 2e-6


def test_wheels_roll_short_of_the_spec_sheet_radius_by_the_load_deflection() -> None:
    ratios = [
        robot_calibration(scenario_from_dict(field(robot_serial=s))).wheel_radius_m
        / SCOUT.wheel_radius_m
        for s in range(80)
    ]
    assert np.mean(ratios) == pytest.approx(1.01, abs=0.0015)
    assert np.std(ratios) == pytest.approx(0.005 * 1.01, rel=0.2)


# --------------------------------------------------------------------------------------------
# IMU
# --------------------------------------------------------------------------------------------


def imu_samples(imu: Imu, seconds: float, force, omega, seed: int = 0) -> tuple:
    rng = np.random.default_rng(seed)
    imu.errors.reset(rng)
    dt = 1.0 / imu.rate_hz
    accel, gyro = [], []
    for k in range(round(seconds * imu.rate_hz)):
        a, g, _ = imu.errors.corrupt(
            np.asarray(force), np.asarray(omega), np.zeros(3), dt, rng, k * dt
        )
        if imu.calibration is not None:
            a, g = imu.calibration.apply(a, g)
        accel.append(a)
        gyro.append(g)
    return np.array(accel), np.array(gyro)


def test_the_imu_driver_removes_what_its_calibration_found() -> None:
    residual, raw = [], []
    for serial in range(6):
        imu = Imu(ImuConfig(), ImuErrorSourceConfig(warm_up_k=0.0), serial)
        accel, _ = imu_samples(imu, 2.0, [0.0, 0.0, 9.81], np.zeros(3), seed=serial)
        unit = imu.errors.field_unit
        # Cross-axis sensitivity is a tilt the six-position fit cannot see (1 % = 0.6 deg).
        cross = (unit.accel_misalignment - np.eye(3)) @ [0.0, 0.0, 9.81]
        residual.append(accel.mean(axis=0) - [0.0, 0.0, 9.81] - cross)
        raw.append(unit.accel_zero_g_mps2)
    # The raw board-level offsets are ~0.25 m/s^2; the fit leaves the turn-on repeatability
    # between the calibration's power-on and this one (0.01 m/s^2 SD per axis).
    assert np.std(raw) > 0.1
    assert np.sqrt(np.mean(np.square(residual))) < 0.03


def test_cross_axis_sensitivity_shows_a_turn_on_the_other_axes() -> None:
    imu = Imu(
        ImuConfig(gyro_noise_density=0.0, gyro_turn_on_bias_sd=0.0, gyro_bias_random_walk=0.0),
        ImuErrorSourceConfig(warm_up_k=0.0, gyro_calibration_s=1e9),
        5,
    )
    _, still_gyro = imu_samples(imu, 1.0, [0, 0, 9.81], np.zeros(3))
    _, turning = imu_samples(imu, 1.0, [0, 0, 9.81], [0.0, 0.0, 1.0])
    seen = turning.mean(axis=0) - still_gyro.mean(axis=0)
    unit = imu.errors.field_unit
    expected = imu.errors.unit.gyro_scale * unit.gyro_misalignment[:, 2]
    np.testing.assert_allclose(seen, expected, atol=3e-4)  # a quantum of the 500 dps range


def test_imu_offsets_drift_as_the_unit_warms_up() -> None:
    cfg = ImuConfig(gyro_noise_density=0.0, gyro_bias_random_walk=0.0)
    source = ImuErrorSourceConfig(warm_up_k=8.0, warm_up_time_constant_s=600.0)
    imu = Imu(cfg, source, 2)
    _, gyro = imu_samples(imu, 900.0, [0, 0, 9.81], np.zeros(3))
    drift = gyro[-200:].mean(axis=0) - gyro[:200].mean(axis=0)
    warm = 8.0 * (1 - np.exp(-900.0 / 600.0))
    np.testing.assert_allclose(
        drift, imu.errors.field_unit.gyro_tempco_radps_per_k * warm, atol=4e-4
    )


def test_imu_readings_are_quantised_and_saturate_at_full_scale() -> None:
    imu = Imu(ImuConfig(), ImuErrorSourceConfig(), 1)
    rng = np.random.default_rng(0)
    imu.errors.reset(rng)
    a, g, _ = imu.errors.corrupt(
        np.array([100.0, 0.0, 9.81]), np.array([0.0, 0.0, 20.0]), np.zeros(3), 0.005, rng
    )
    lsb_accel = 2 * 4 * 9.81 / 65536
    assert a[0] == pytest.approx(4 * 9.81, abs=2 * lsb_accel)  # +-4 g full scale
    assert g[2] == pytest.approx(np.radians(500.0), abs=1e-3)  # +-500 dps
    np.testing.assert_allclose(a / lsb_accel, np.round(a / lsb_accel), atol=1e-6)


# --------------------------------------------------------------------------------------------
# GNSS
# --------------------------------------------------------------------------------------------


def autocorrelation(x: np.ndarray, lag: int) -> float:
    """Of a zero-mean process (the error's mean is known to be zero: none removed)."""
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def test_rtk_fixed_errors_are_correlated_over_minutes() -> None:
    ideal = Gnss(GnssConfig(), CanopyConfig(), open_sky())
    source = GnssErrorSourceConfig(link_outage_rate_per_s=0.0, sky_rate_deg_per_min=0.0)
    fielded = Gnss(GnssConfig(), CanopyConfig(), open_sky(), source)
    at_1s, at_tau, white = [], [], []
    for seed in range(3):
        errors = np.array(
            [
                e
                for f, e in run_gnss(fielded, still((0, 0, 0.7)), 2400.0, seed)
                if f.quality == FixQuality.RTK_FIXED
            ]
        )
        east = errors[:, 0]
        at_1s.append(autocorrelation(east, 10))
        at_tau.append(autocorrelation(east, 1200))
        ideal_east = np.array([e[0] for _, e in run_gnss(ideal, still((0, 0, 0.7)), 120.0, seed)])
        white.append(autocorrelation(ideal_east, 10))
    # 80 % of the variance decays with a 120 s time constant: 0.8 exp(-1 / 120) at 1 s,
    # 0.8 / e at 120 s (20 correlation times per record, three records).
    assert np.mean(at_1s) == pytest.approx(0.8 * np.exp(-1 / 120), abs=0.08)
    assert np.mean(at_tau) == pytest.approx(0.8 / np.e, abs=0.15)
    assert abs(np.mean(white)) < 0.1


def test_reported_sigma_is_the_configured_fraction_of_the_true_one() -> None:
    gnss = Gnss(
        GnssConfig(), CanopyConfig(), open_sky(), GnssErrorSourceConfig(reported_sigma_ratio=0.5)
    )
    out = run_gnss(gnss, still((0, 0, 0.7)), 20.0, 0)
    fixed = [f for f, _ in out if f.quality == FixQuality.RTK_FIXED]
    np.testing.assert_allclose(fixed[-1].sigma_enu_m, 0.5 * gnss.last_true_sigma_m)


def test_power_on_takes_the_time_to_first_fix_and_to_converge() -> None:
    source = GnssErrorSourceConfig(
        time_to_first_fix_s=2.0, rtk_convergence_s=10.0, link_outage_rate_per_s=0.0
    )
    gnss = Gnss(GnssConfig(), CanopyConfig(), open_sky(), source)
    out = run_gnss(gnss, still((0, 0, 0.7)), 20.0, 0)
    stamps = np.array([f.stamp_s for f, _ in out])
    quality = np.array([f.quality for f, _ in out])
    assert np.all(quality[stamps < 2.0] == FixQuality.NONE)
    assert np.all(quality[(stamps >= 2.0) & (stamps < 12.0)] == FixQuality.RTK_FLOAT)
    assert np.all(quality[stamps >= 12.0] == FixQuality.RTK_FIXED)


def test_a_correction_outage_falls_back_to_single_and_must_fix_again() -> None:
    source = GnssErrorSourceConfig(
        time_to_first_fix_s=0.0,
        rtk_convergence_s=0.0,
        link_outage_rate_per_s=1 / 60,
        link_outage_mean_s=30.0,
        correction_timeout_s=10.0,
    )
    gnss = Gnss(GnssConfig(), CanopyConfig(), open_sky(), source)
    quality = np.array([f.quality for f, _ in run_gnss(gnss, still((0, 0, 0.7)), 1200.0, 1)])
    single = np.mean(quality == FixQuality.SINGLE)
    # Outages of 30 s once a minute on average, the first 10 s of each bridged: the receiver
    # is without corrections about a quarter of the time (20 of 90 s), plus the re-fix time.
    assert 0.1 < single < 0.45
    assert np.mean(quality == FixQuality.RTK_FIXED) > 0.4


def test_canopy_porosity_changes_the_clear_satellites_in_the_field_model_only() -> None:
    orchard = OrchardConfig(n_rows=3, trees_per_row=12, canopy={"clusters_per_m": 5.0})
    layout = generate_layout(orchard, np.random.default_rng(0))
    caster = SceneRaycaster(static_mesh(layout))
    lane = layout.lanes[0].points_xy_m
    spots = [(*lane[i], 0.7) for i in np.linspace(20, len(lane) - 20, 8).astype(int)]

    def clear(porosity: float, source) -> float:
        gnss = Gnss(GnssConfig(), CanopyConfig(porosity=porosity), caster, source)
        gnss.reset(np.random.default_rng(0))
        rng = np.random.default_rng(1)
        return float(np.mean([gnss.look(np.array(p), rng).clear for p in spots]))

    source = GnssErrorSourceConfig(sky_rate_deg_per_min=0.0)
    assert clear(0.6, source) > clear(0.2, source) + 1.0
    assert clear(0.6, None) == clear(0.2, None)


def test_satellites_move_across_the_sky() -> None:
    gnss = Gnss(
        GnssConfig(), CanopyConfig(), open_sky(), GnssErrorSourceConfig(sky_rate_deg_per_min=0.5)
    )
    gnss.reset(np.random.default_rng(0))
    start, later = gnss.sky_at(0.0), gnss.sky_at(600.0)
    n = min(len(start.azimuth_rad), len(later.azimuth_rad))
    start_dirs = start.directions_enu()[:n]
    moved = np.degrees(
        np.arccos(
            np.clip(np.sum(start_dirs * gnss.sky_at(600.0).directions_enu()[:n], axis=1), -1, 1)
        )
    )
    assert np.median(moved) == pytest.approx(5.0, rel=0.25)


def nlos_scene() -> SceneRaycaster:
    """A post 3 m north of the antenna blocks a satellite; a wall 3.9 m south reflects it."""
    ground = trimesh.creation.box(extents=(100.0, 100.0, 0.1))
    ground.apply_translation((0.0, 0.0, -0.05))
    blocker = trimesh.creation.box(extents=(1.0, 0.2, 3.0))
    blocker.apply_translation((0.0, 3.0, 1.5))
    reflector = trimesh.creation.box(extents=(2.0, 0.2, 6.0))
    reflector.apply_translation((0.0, -4.0, 3.0))
    return SceneRaycaster(
        mesh_scene(
            (ground, GeomCategory.GROUND),
            (blocker, GeomCategory.POST),
            (reflector, GeomCategory.TREE),
        )
    )


def test_a_blocked_satellite_is_tracked_off_a_reflector_with_its_extra_path() -> None:
    elevation = np.radians(30.0)
    antenna = np.array([0.0, 0.0, 1.0])
    views = {}
    for reach in (20.0, 3.0, 0.0):
        source = GnssErrorSourceConfig(sky_rate_deg_per_min=0.0, nlos_max_range_m=reach)
        gnss = Gnss(GnssConfig(), CanopyConfig(), nlos_scene(), source)
        gnss.reset(np.random.default_rng(0))
        gnss.sky = Sky(np.array([0.0]), np.array([elevation]))  # due north
        views[reach] = gnss.look(antenna, np.random.default_rng(1))
        if reach == 20.0:
            extra, _ = gnss._reflected_extra_path(
                antenna, gnss.sky, np.array([0]), np.random.default_rng(1)
            )
            # Reflected 3.9 m behind the antenna: 2 d cos(e).
            assert extra[0] == pytest.approx(2.0 * 3.9 * np.cos(elevation), abs=1e-3)
    assert (views[20.0].nlos, views[20.0].blocked, views[20.0].clear) == (1, 0, 0)
    assert views[20.0].usable == 1
    # A reflector out of reach, or reflections off: the satellite is simply blocked.
    for reach in (3.0, 0.0):
        assert (views[reach].nlos, views[reach].blocked) == (0, 1)


def test_long_ranges_bias_a_code_solution_by_their_least_squares_projection() -> None:
    sky = Sky(
        np.radians([0.0, 90.0, 180.0, 270.0, 45.0, 200.0]), np.radians([20, 35, 50, 25, 80, 60])
    )
    u = sky.directions_enu()
    # The same bias on every satellite is a clock offset: no position error.
    assert np.allclose(code_solution_bias(u, np.full(6, 5.0)), 0.0, atol=1e-9)
    # A bias on one satellite moves the solution; the residuals are orthogonal to the design.
    bias = np.array([0.0, 0.0, 0.0, 6.0, 0.0, 0.0])
    dx = code_solution_bias(u, bias)
    design = np.column_stack([-u, np.ones(6)])
    clock = np.linalg.lstsq(design, bias, rcond=None)[0][3]
    residual = bias - design @ np.concatenate([dx, [clock]])
    assert np.allclose(design.T @ residual, 0.0, atol=1e-9)
    # Satellite 3 is due west: its long range pushes the solution east, by metres.
    assert dx[0] > 1.0 and np.linalg.norm(dx) > 3.0
    # Weighted by C/N0, a weak (reflected) range moves the solution less.
    cn0 = np.array([45.0, 45.0, 45.0, 37.0, 45.0, 45.0])
    assert np.linalg.norm(code_solution_bias(u, bias, cn0)) < 0.5 * np.linalg.norm(dx)
    # Fault exclusion: with seven satellites a 6 m range is found and left out; a 1 m one,
    # under the exclusion threshold, gets through.
    sky7 = Sky(
        np.radians([0, 90, 180, 270, 45, 200, 300]), np.radians([20, 35, 50, 25, 80, 60, 40])
    )
    u7 = sky7.directions_enu()
    big = np.array([0.0, 0.0, 0.0, 6.0, 0.0, 0.0, 0.0])
    assert np.allclose(code_solution_bias(u7, big, exclusion_m=2.0), 0.0, atol=1e-9)
    assert np.linalg.norm(code_solution_bias(u7, big / 6.0, exclusion_m=2.0)) > 0.2
    assert np.all(code_solution_bias(u[:3], bias[:3]) == 0.0)


# --------------------------------------------------------------------------------------------
# LiDAR
# --------------------------------------------------------------------------------------------


def wall_lidar(source, caster: SceneRaycaster | None = None):
    """A field LiDAR at the origin, 10 m from a wall (or in ``caster``'s scene), no noise."""
    if caster is None:
        wall = trimesh.creation.box(extents=(0.2, 60.0, 30.0))
        wall.apply_translation((10.0, 0.0, 0.0))
        caster = SceneRaycaster(mesh_scene((wall, GeomCategory.POST)))
    return Lidar(
        LidarConfig(range_noise_m=0.0, dropout_probability=0.0),
        CanopyConfig(),
        caster,
        Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])),
        source,
        7,
    )


def test_each_laser_has_its_own_range_offset_and_points_use_the_nominal_beams() -> None:
    source = LidarErrorSourceConfig(range_noise_per_m=0.0, elevation_sd_deg=0.0)
    lidar = wall_lidar(source)
    scan = lidar.measure(still((0.0, 0.0, 0.0)), np.random.default_rng(0))
    ahead = np.abs(scan.azimuth_rad) < 0.05
    x = scan.points_m[ahead, 0] / np.cos(scan.azimuth_rad[ahead])
    for ring in range(16):
        rows = scan.ring[ahead] == ring
        laser = np.flatnonzero(lidar.pattern.ring == ring)[0]
        elevation = np.radians(lidar.pattern.elevation_deg[laser])
        seen = np.median(scan.range_m[ahead][rows] * np.cos(elevation)) - 9.9
        assert seen == pytest.approx(lidar.range_offset_m[laser] * np.cos(elevation), abs=3e-3)
    assert np.std(lidar.range_offset_m) > 0.003 and np.isfinite(x).all()
    assert scan.intensity is not None and scan.intensity.dtype == np.uint8


def test_a_beam_straddling_a_trunk_edge_returns_a_mixed_pixel_as_often_as_its_footprint_says():
    # A 1 m wide trunk 0.4 m in front of a wall: closer than the pulse resolution, so a
    # footprint across either edge returns one merged range between the two surfaces.
    wall = trimesh.creation.box(extents=(0.2, 60.0, 30.0))
    wall.apply_translation((10.0, 0.0, 0.0))
    trunk = trimesh.creation.box(extents=(0.2, 1.0, 30.0))
    trunk.apply_translation((9.6, 0.0, 0.0))
    caster = SceneRaycaster(mesh_scene((wall, GeomCategory.POST), (trunk, GeomCategory.TREE)))

    def mixed_per_edge(
        divergence_mrad: float, resolution_m: float = 0.75, exit_m: float = 0.0
    ) -> float:
        source = LidarErrorSourceConfig(
            range_noise_per_m=0.0,
            elevation_sd_deg=0.0,
            range_offset_sd_m=0.0,
            beam_divergence_mrad=divergence_mrad,
            pulse_resolution_m=resolution_m,
            beam_exit_width_m=exit_m,
        )
        lidar = wall_lidar(source, caster)
        rng = np.random.default_rng(0)
        counts = []
        for _ in range(12):
            scan = lidar.measure(still((0.0, 0.0, 0.0)), rng)
            x = scan.points_m[:, 0]
            counts.append(np.sum((x > 9.5 + 0.01) & (x < 9.9 - 0.01)))
        return float(np.mean(counts)) / (2 * 16)  # two edges, sixteen lasers

    step_mrad = 2e3 * np.pi / LidarConfig().columns
    assert mixed_per_edge(3.0) == pytest.approx(3.0 / step_mrad, rel=0.15)
    assert mixed_per_edge(1.5) == pytest.approx(1.5 / step_mrad, rel=0.2)
    # The beam's width at the exit adds its angle at the edge's range (9.5 m).
    assert mixed_per_edge(3.0, exit_m=0.0127) == pytest.approx(
        (3.0 + 12.7 / 9.5) / step_mrad, rel=0.15
    )
    # No footprint, or surfaces the pulse resolves: no point between the two.
    assert mixed_per_edge(0.0) == 0.0
    assert mixed_per_edge(3.0, resolution_m=0.2) == 0.0


@pytest.mark.parametrize("range_m", [3.0, 8.0])
def test_a_thin_wire_returns_wherever_the_beam_footprint_covers_it(range_m: float) -> None:
    # A horizontal 5 mm wire across the view, the sensor raised through 200 evenly spaced
    # heights over 0.2 m: the level laser's firing straight at it returns from the wire at
    # the heights where the wire lies in its footprint, (2 r + beam height) / 0.2 of them,
    # not only where the ray crosses the wire's 5 mm.
    radius_m = 0.0025
    start, end = np.array([range_m, -10.0, 1.5]), np.array([range_m, 10.0, 1.5])
    wire = trimesh.creation.cylinder(radius_m, segment=np.array([start, end]), sections=12)
    caster = SceneRaycaster(mesh_scene((wire, GeomCategory.WIRE)))

    def wire_heights(source: LidarErrorSourceConfig) -> int:
        lidar = Lidar(
            LidarConfig(range_noise_m=0.0, dropout_probability=0.0),
            CanopyConfig(),
            caster,
            Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])),
            source,
            7,
            wires=(start[None], end[None], radius_m),
        )
        laser = int(np.argmin(np.abs(lidar.pattern.elevation_deg)))
        tan_e = np.tan(np.radians(lidar.pattern.elevation_deg[laser]))
        crossing_z = 1.5 - range_m * tan_e  # the sensor height whose laser hits the axis
        rng = np.random.default_rng(0)
        count = 0
        for z in crossing_z + np.linspace(-0.1, 0.1, 200):
            scan = lidar.measure(still((0.0, 0.0, z)), rng)
            ahead = (scan.ring == lidar.pattern.ring[laser]) & (scan.azimuth_rad == 0.0)
            count += int(np.any(ahead))
        return count

    quiet = {"range_noise_per_m": 0.0, "elevation_sd_deg": 0.0, "range_offset_sd_m": 0.0}
    source = LidarErrorSourceConfig(**quiet)
    beam_height_m = source.beam_exit_height_m + 1.5e-3 * range_m
    expected = 200 * (2 * radius_m + beam_height_m) / 0.2
    assert wire_heights(source) == pytest.approx(expected, abs=3)
    # An infinitesimal ray (no footprint) sees the wire over its diameter only.
    thin = LidarErrorSourceConfig(
        **quiet,
        beam_divergence_mrad=0.0,
        beam_divergence_vertical_mrad=0.0,
        beam_exit_width_m=0.0,
        beam_exit_height_m=0.0,
    )
    assert wire_heights(thin) == pytest.approx(200 * 2 * radius_m / 0.2, abs=2)


def test_ground_returns_come_from_inside_the_grass() -> None:
    ground = trimesh.creation.box(extents=(200.0, 200.0, 0.2))
    ground.apply_translation((0.0, 0.0, -0.1))  # its top at z = 0
    caster = SceneRaycaster(mesh_scene((ground, GeomCategory.GROUND)))
    quiet = LidarErrorSourceConfig(
        range_noise_per_m=0.0, elevation_sd_deg=0.0, range_offset_sd_m=0.0
    )

    def mean_height(grass_m: float, penetration_m: float) -> float:
        lidar = Lidar(
            LidarConfig(range_noise_m=0.0, dropout_probability=0.0),
            CanopyConfig(),
            caster,
            Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])),
            quiet,
            7,
            grass_height_m=grass_m,
            grass_penetration_m=penetration_m,
        )
        scan = lidar.measure(still((0.0, 0.0, 0.7)), np.random.default_rng(0))
        z = 0.7 + scan.points_m[:, 2]
        return float(np.mean(z[scan.points_m[:, 2] < -0.3]))  # points on the ground

    # E[max(h - X, 0)] for X ~ Exp(mean d): h - d (1 - exp(-h / d)).
    h, d = 0.1, 0.03
    assert mean_height(h, d) == pytest.approx(h - d * (1 - np.exp(-h / d)), abs=0.004)
    assert mean_height(0.0, 0.0) == pytest.approx(0.0, abs=0.002)  # bare soil


def test_the_grass_grows_between_the_mapping_day_and_the_run() -> None:
    run = scenario_from_dict({**SMALL, **field()})
    ground, changes = run.realism.ground, run.realism.orchard_changes
    assert grass(run) == (ground.grass_height_m + changes.grass_growth_m, 0.03)
    assert grass(mapping_scenario(run)) == (ground.grass_height_m, 0.03)
    assert grass(scenario_from_dict(SMALL)) == (0.0, 0.0)  # ideal: no grass


def test_range_noise_grows_with_range() -> None:
    source = LidarErrorSourceConfig(
        range_offset_sd_m=0.0, elevation_sd_deg=0.0, range_noise_per_m=2e-3
    )
    lidar = wall_lidar(source)
    lidar.cfg = LidarConfig(range_noise_m=0.01, dropout_probability=0.0)
    scan = lidar.measure(still((0.0, 0.0, 0.0)), np.random.default_rng(0))
    ahead = np.abs(scan.azimuth_rad) < 0.3
    # Along each beam the wall is at 9.9 / (cos(el) cos(az)): residuals against that.
    laser_el = np.radians(np.asarray(lidar.pattern.elevation_deg))[np.argsort(lidar.pattern.ring)][
        scan.ring[ahead]
    ]
    expected = 9.9 / (np.cos(laser_el) * np.cos(scan.azimuth_rad[ahead]))
    residual = scan.range_m[ahead] - expected
    assert np.std(residual) == pytest.approx(0.01 + 2e-3 * np.mean(expected), rel=0.15)


def canopy_rays(n: int) -> tuple[SceneRaycaster, np.ndarray, np.ndarray]:
    """A small orchard's caster and ``n`` rays in random directions from inside a row."""
    layout = generate_layout(OrchardConfig(n_rows=3, trees_per_row=8), np.random.default_rng(0))
    dirs = np.random.default_rng(2).normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return SceneRaycaster(static_mesh(layout)), np.tile([0.0, 3.0, 1.5], (n, 1)), dirs


def test_the_field_canopy_is_coherent_between_sweeps() -> None:
    points = np.random.default_rng(0).uniform(-5, 5, (20_000, 3))
    cluster = np.random.default_rng(1).integers(0, 50, 20_000)
    first = coherent_pass(points, cluster, 0.08, 0.35)
    again = coherent_pass(points, cluster, 0.08, 0.35)
    np.testing.assert_array_equal(first, again)
    assert np.mean(first) == pytest.approx(0.35, abs=0.015)
    # Two spots in one 8 cm cell answer alike; the share over cells is the porosity.
    nudged = coherent_pass(np.floor(points / 0.08) * 0.08 + 0.01, cluster, 0.08, 0.35)
    np.testing.assert_array_equal(first, nudged)

    caster, origin, dirs = canopy_rays(2000)
    a = caster.cast(origin, dirs, 50.0, 0.35, np.random.default_rng(3), canopy_cell_m=0.08)
    b = caster.cast(origin, dirs, 50.0, 0.35, np.random.default_rng(4), canopy_cell_m=0.08)
    np.testing.assert_array_equal(a.face, b.face)
    c = caster.cast(origin, dirs, 50.0, 0.35, np.random.default_rng(3))
    d = caster.cast(origin, dirs, 50.0, 0.35, np.random.default_rng(4))
    assert np.any(c.face != d.face)


def test_clusters_sway_downwind_by_the_drag_law_at_their_branch_frequency() -> None:
    still_gusts = WindConfig(speed_mps=5.0, gust_factor=1.0, sway_m_at_5mps=0.05)
    sway = CanopySway(still_gusts)
    times = np.arange(0.0, 60.0, 0.02)
    track = np.array([sway.displacement_m(np.arange(40), t) for t in times])  # (T, 40, 3)
    along = track @ sway.downwind_enu
    # Wind from 240 deg blows towards 60 deg; the mean lean is the 5 m/s sway.
    assert sway.downwind_enu[:2] == pytest.approx([np.sin(np.radians(60)), 0.5], abs=1e-9)
    assert np.mean(along) == pytest.approx(0.05, rel=0.05)
    # Twice the wind, four times the lean (drag).
    double = CanopySway(still_gusts.model_copy(update={"speed_mps": 10.0}))
    assert np.mean(
        [double.displacement_m(np.arange(40), t) @ double.downwind_enu for t in times]
    ) == (pytest.approx(0.2, rel=0.05))
    # Each cluster swings at its own frequency within +-30 % of the branch's 1.5 Hz.
    spectrum = np.abs(np.fft.rfft(along - along.mean(axis=0), axis=0))
    peak_hz = np.fft.rfftfreq(len(times), 0.02)[np.argmax(spectrum, axis=0)]
    assert np.all((peak_hz > 1.5 * 0.68) & (peak_hz < 1.5 * 1.32))
    assert np.std(peak_hz) > 0.1
    # Gusts: the speed reaches the gust factor times the mean once a period.
    gusty = CanopySway(WindConfig(speed_mps=4.0, gust_factor=1.5, gust_period_s=20.0))
    speeds = [gusty.speed_mps(t) for t in times]
    assert max(speeds) == pytest.approx(6.0, rel=1e-3) and min(speeds) == pytest.approx(4.0)


def test_the_gaps_in_a_swaying_canopy_move_between_sweeps() -> None:
    caster, origin, dirs = canopy_rays(4000)

    def changed(speed_mps: float) -> float:
        sway = CanopySway(WindConfig(speed_mps=speed_mps))
        faces = [
            caster.cast(
                origin,
                dirs,
                50.0,
                0.35,
                canopy_cell_m=0.08,
                canopy_shift_m=sway.displacement_m(np.arange(caster.n_clusters), t),
            ).face
            for t in (1.0, 1.3)
        ]
        return float(np.mean(faces[0] != faces[1]))

    assert changed(0.0) == 0.0
    assert 0.0 < changed(2.0) < changed(6.0)


# --------------------------------------------------------------------------------------------
# Clocks, encoders, the mapping day, the map key
# --------------------------------------------------------------------------------------------


def test_stamps_are_late_by_a_fixed_offset_and_jitter() -> None:
    scenario = scenario_from_dict({**SMALL, **field()})
    layout = make_layout(scenario.orchard, np.random.default_rng(0))
    session = Session(scenario, layout, start_pose(layout, scenario))
    try:
        deliveries = []
        for _ in range(100):
            deliveries += session.step(Twist(0.0, 0.0))
        suite: SensorSuite = session.suite
    finally:
        session.close()
    for name in ("imu", "gnss", "wheel_odometry"):
        lag = np.array([d.stamp_s - d.reading.stamp_s for d in deliveries if d.name == name])
        offset = suite._clock_offset_s[name]
        jitter = suite._clock_jitter_s[name]
        assert np.all(lag >= offset - 1e-12), name
        assert np.mean(lag) == pytest.approx(offset + jitter * np.sqrt(2 / np.pi), abs=jitter), name


def test_missed_encoder_counts_shorten_the_distance_by_their_probability() -> None:
    adr = np.arange(4)
    encoder = WheelEncoders(WheelOdometryConfig(), adr, missed_count_probability=0.01)
    encoder.reset(np.random.default_rng(0))

    class State:
        class data:  # noqa: N801
            qpos = np.zeros(4)

        stamp_s = 0.0

    rng = np.random.default_rng(0)
    for k in range(1, 301):
        State.data.qpos[:] = 2 * np.pi * 0.05 * k  # 0.05 turns per sample
        ticks = encoder.measure(State, rng).ticks
    rolled = np.floor(0.05 * 300 * encoder.cfg.ticks_per_revolution)
    assert np.mean(ticks) == pytest.approx(rolled * 0.99, rel=0.002)


def test_the_mapping_drive_is_another_day_in_the_same_orchard() -> None:
    scenario = scenario_from_dict({**SMALL, **field()})
    drive = mapping_scenario(scenario)
    assert drive.realism.day == scenario.realism.day + 1
    assert drive.orchard == scenario.orchard and drive.seed == scenario.seed
    same_day = mapping_scenario(
        scenario_from_dict({**SMALL, **field(mapping_day={"enabled": False})})
    )
    assert same_day.realism.day == scenario.realism.day
    layout = make_layout(scenario.orchard, np.random.default_rng(0))
    skies = []
    for s in (scenario, drive):
        session = Session(s, layout, start_pose(layout, s))
        skies.append(
            next(x for x in session.suite.sensors if x.name == "gnss").sky.azimuth_rad.copy()
        )
        session.close()
    assert not np.allclose(skies[0], skies[1])


def test_the_map_key_changes_with_anything_that_changes_the_map() -> None:
    base = scenario_from_dict(SMALL)
    key = map_hash(base)
    for change in (
        {"sensors": {"imu": {"accel_noise_density": 0.01}}},
        {"realism": {"profile": "field"}},
        {"sensors": {"gnss": {"n_satellites": 12}}},
    ):
        assert map_hash(scenario_from_dict({**SMALL, **change})) != key, change
    # Not the localizer or the speed of the run that uses the map.
    for same in ({"nav": {"localizer": "ndt"}}, {"robot": {"speed_mps": 1.5}}, {"name": "x"}):
        assert map_hash(scenario_from_dict({**SMALL, **same})) == key, same


def test_simulate_is_deterministic_under_field_realism() -> None:
    scenario = scenario_from_dict({**SMALL, **field(), "sim": {"max_duration_s": 20.0}})
    a, b = simulate(scenario), simulate(scenario)
    np.testing.assert_array_equal(a.truth.position_m, b.truth.position_m)
    np.testing.assert_array_equal(a.estimate.position_m, b.estimate.position_m)


# --------------------------------------------------------------------------------------------
# Camera
# --------------------------------------------------------------------------------------------


def field_camera_intrinsics() -> CameraIntrinsics:
    ideal = intrinsics_for(CameraConfig())
    return dataclasses.replace(ideal, distortion=CameraErrorSourceConfig().distortion)


def test_the_lens_bends_a_straight_edge_as_its_model_says() -> None:
    intrinsics = field_camera_intrinsics()
    maps = lens_maps(intrinsics)
    image = np.zeros((intrinsics.height_px, intrinsics.width_px, 3), np.uint8)
    image[:, 100:104] = 255  # a straight vertical bar in the pinhole image, near the edge
    quiet = CameraErrorSourceConfig(read_noise_dn=0.0, shot_noise_dn2_per_dn=0.0)
    out = field_image(image, maps, intrinsics.fx_px, 0.0, quiet, np.random.default_rng(0))
    rows = np.arange(20, intrinsics.height_px - 20, 20).astype(float)
    # Where the lens model puts points of the bar's centre line (x = 101.5) in the image.
    k = intrinsics.matrix()
    rays = cv2.undistortPoints(
        np.column_stack([np.full(len(rows), 101.5), rows]).reshape(-1, 1, 2), k, None
    ).reshape(-1, 2)
    predicted, _ = cv2.projectPoints(
        np.column_stack([rays, np.ones(len(rows))]),
        np.zeros(3),
        np.zeros(3),
        k,
        np.asarray(intrinsics.distortion),
    )
    predicted = predicted.reshape(-1, 2)
    inside = (predicted[:, 1] >= 0) & (predicted[:, 1] <= intrinsics.height_px - 1)
    columns = np.arange(image.shape[1])
    seen = np.array(
        [
            np.average(columns, weights=out[round(y), :, 0].astype(float) + 1e-9)
            for y in predicted[inside, 1]
        ]
    )
    assert np.ptp(predicted[inside, 0]) > 5.0  # barrel distortion bends it by several px
    np.testing.assert_allclose(seen, predicted[inside, 0], atol=0.6)


def test_camera_noise_and_motion_blur_follow_their_parameters() -> None:
    intrinsics = field_camera_intrinsics()
    identity = lens_maps(dataclasses.replace(intrinsics, distortion=(0.0,) * 5))
    grey = np.full((intrinsics.height_px, intrinsics.width_px, 3), 128, np.uint8)
    source = CameraErrorSourceConfig()
    noisy = field_image(grey, identity, intrinsics.fx_px, 0.0, source, np.random.default_rng(0))
    assert np.std(noisy.astype(float)) == pytest.approx(np.sqrt(2.0**2 + 0.25 * 128), rel=0.05)
    edge = np.zeros_like(grey)
    edge[:, 640:] = 255
    quiet = CameraErrorSourceConfig(read_noise_dn=0.0, shot_noise_dn2_per_dn=0.0, exposure_s=0.01)
    blurred = field_image(edge, identity, intrinsics.fx_px, 1.0, quiet, np.random.default_rng(0))
    ramp = np.count_nonzero((blurred[360, :, 0] > 10) & (blurred[360, :, 0] < 245))
    # 1 rad/s over 10 ms sweeps fx * 0.01 = 6 px: the edge becomes a ramp of that length.
    assert ramp == pytest.approx(intrinsics.fx_px * 0.01, abs=1.5)


def test_auto_exposure_steers_the_frame_to_its_set_point_within_the_sensor_limits() -> None:
    intrinsics = field_camera_intrinsics()
    identity = lens_maps(dataclasses.replace(intrinsics, distortion=(0.0,) * 5))
    source = CameraErrorSourceConfig()
    rng = np.random.default_rng(0)
    for scene_dn, expect_s in ((40.0, 0.004 * 110 / 40), (4.0, source.max_exposure_s)):
        scene = np.full((intrinsics.height_px, intrinsics.width_px, 3), scene_dn, np.uint8)
        exposure_s = source.exposure_s
        for _ in range(20):
            frame = field_image(scene, identity, intrinsics.fx_px, 0.0, source, rng, exposure_s)
            exposure_s = next_exposure(exposure_s, float(frame.mean()), source)
        assert exposure_s == pytest.approx(expect_s, rel=0.02)
        # Linear light: the frame's level is the scene's times the exposure's gain.
        assert frame.mean() == pytest.approx(scene_dn * exposure_s / 0.004, rel=0.03)
    # Too dark for the longest exposure: the frame stays dark (20 DN, not the set-point).
    assert frame.mean() < 25
    bright = np.full((10, 10, 3), 250, np.uint8)
    assert next_exposure(source.min_exposure_s, 250.0, source) == source.min_exposure_s
    assert (
        field_image(
            bright,
            lens_maps(
                dataclasses.replace(
                    intrinsics,
                    width_px=10,
                    height_px=10,
                    cx_px=4.5,
                    cy_px=4.5,
                    distortion=(0.0,) * 5,
                )
            ),
            intrinsics.fx_px,
            0.0,
            CameraErrorSourceConfig(read_noise_dn=0, shot_noise_dn2_per_dn=0),
            rng,
            0.008,
        ).max()
        == 255
    )


def test_sun_glare_follows_the_inverse_square_of_the_angle_and_needs_the_sun_in_front() -> None:
    intrinsics = intrinsics_for(CameraConfig())
    rays = pixel_rays(intrinsics)
    centre = rays[round(intrinsics.cy_px), round(intrinsics.cx_px)]
    np.testing.assert_allclose(centre, [0.0, 0.0, 1.0], atol=2e-3)
    up = np.radians(10.0)  # the sun 10 degrees above the optical axis (optical y is down)
    sun = np.array([0.0, -np.sin(up), np.cos(up)])
    glare = sun_glare_dn(rays, sun, 0.8, 2.0)
    assert glare is not None
    # At the image centre, 10 degrees from the sun: 255 * 0.8 * pi * k * cos(10) / 10^2.
    expected = 255 * 0.8 * np.pi * 2.0 * np.cos(up) / 10.0**2
    assert glare[round(intrinsics.cy_px), round(intrinsics.cx_px)] == pytest.approx(
        expected, rel=0.01
    )
    sun_row = round(intrinsics.cy_px - intrinsics.fy_px * np.tan(up))
    assert glare[sun_row, round(intrinsics.cx_px)] > 255  # the sun's disk saturates
    assert sun_glare_dn(rays, -sun, 0.8, 2.0) is None  # the sun behind the camera
    assert sun_glare_dn(rays, sun, 0.8, 0.0) is None  # a lens without glare


@pytest.mark.parametrize(
    ("light", "converges"), [({}, True), ({"intensity": 0.02, "ambient": 0.02}, False)]
)
def test_the_field_camera_exposes_for_the_light_of_its_scene(light: dict, converges: bool) -> None:
    lighting = {"sun_elevation_deg": 8.0, "sun_azimuth_deg": 90.0, **light}  # low, east
    scenario = scenario_from_dict(
        {
            **SMALL,
            **field(),
            "orchard": {**SMALL["orchard"], "lighting": lighting},
            "sensors": {"camera": {"enabled": True, "width_px": 320, "height_px": 180}},
        }
    )
    layout = make_layout(scenario.orchard, np.random.default_rng(0))
    session = Session(scenario, layout, (-3.0, 3.0, 0.0))  # looking east, into the sun
    try:
        (camera,) = [s for s in session.suite.sensors if s.name == "camera"]
        means = []
        for _ in range(100):
            means += [
                float(d.reading.image_rgb.mean())
                for d in session.step(Twist(0.0, 0.0))
                if d.name == "camera"
            ]
    finally:
        session.close()
    source = CameraErrorSourceConfig()
    if converges:  # 2 s at 10 Hz: within 1 DN of the set-point, not at a limit
        assert means[-1] == pytest.approx(source.auto_exposure_target_dn, abs=1.0)
        assert source.exposure_s < camera.exposure_s < source.max_exposure_s
    else:  # dusk: the longest exposure, and still dark
        assert camera.exposure_s == source.max_exposure_s
        # (the sky's texture does not dim with the light: it keeps the frame from black)
        assert means[-1] < source.auto_exposure_target_dn - 10


def test_the_field_camera_renders_every_frame_at_its_stamp() -> None:
    scenario = scenario_from_dict(
        {
            **SMALL,
            **field(),
            "sensors": {"camera": {"enabled": True, "width_px": 320, "height_px": 180}},
        }
    )
    layout = make_layout(scenario.orchard, np.random.default_rng(0))
    session = Session(scenario, layout, (-20.0, -20.0, 0.0))  # far from every tag
    try:
        frames = []
        for _ in range(50):
            frames += [d for d in session.step(Twist(0.0, 0.0)) if d.name == "camera"]
    finally:
        session.close()
    assert len(frames) == 10  # 1 s at 10 Hz, though no tag is in view
    lag = np.array([d.reading.stamp_s - d.stamp_s for d in frames])
    # Rendered at the first physics step at or after the ideal time, stamped then (clock
    # offsets aside, which make a stamp earlier).
    assert np.all(lag <= 0.002 + 1e-9)
    believed = frames[0].reading.intrinsics
    assert believed.distortion == CameraErrorSourceConfig().distortion
    assert believed.fx_px != intrinsics_for(scenario.sensors.camera).fx_px


def test_the_orchard_changes_between_mapping_and_the_run() -> None:
    scenario = scenario_from_dict(
        {
            **SMALL,
            "orchard": {"n_rows": 6, "trees_per_row": 40},
            **field(orchard_changes={"removed_tree_fraction": 0.05}),
        }
    )
    before = make_layout(scenario.orchard, np.random.default_rng(0))
    changes = scenario.realism.orchard_changes
    after = changed_layout(before, changes, np.random.default_rng(1))
    assert before.n_trees - after.n_trees == pytest.approx(0.05 * before.n_trees, abs=6)
    assert len(after.tree_base_xyz_m) == after.n_trees
    kept_clusters = len(after.canopy.tree) / len(before.canopy.tree)
    assert kept_clusters == pytest.approx(0.95 * 0.9, abs=0.03)
    assert after.canopy.tree.max() < after.n_trees
    assert np.median(after.canopy.radii_m) == pytest.approx(
        1.1 * np.median(before.canopy.radii_m), rel=0.05
    )
    np.testing.assert_array_equal(after.post_base_xyz_m, before.post_base_xyz_m)
    # The mapping drive sees the orchard as it was.
    assert not mapping_scenario(scenario).realism.on("orchard_changes")
    assert (
        build_model(after, scenario.robot, (0.0, 0.0, 0.0)).ngeom
        < build_model(before, scenario.robot, (0.0, 0.0, 0.0)).ngeom
    )


def test_the_map_table_refuses_a_bad_sweep_and_lists_cached_maps(tmp_path, monkeypatch) -> None:
    from orchard_sim.viz.map_table import main, map_rows

    assert main([str(tmp_path / "missing.yaml"), str(tmp_path / "out.csv")]) == 2
    assert not (tmp_path / "out.csv").exists()
    base = tmp_path / "base.yaml"
    base.write_text(yaml.safe_dump({**SMALL, "nav": {"localizer": "ndt"}}))
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text("base: base.yaml\ngrid: {seed: [2]}\n")
    monkeypatch.setenv("ORCHARD_SIM_CACHE", str(tmp_path / "cache"))
    assert map_rows(sweep) == []  # nothing cached yet
    folder = (
        tmp_path / "cache" / map_hash(scenario_from_dict({**SMALL, "nav": {"localizer": "ndt"}}))
    )
    folder.mkdir(parents=True)
    stored = {"map_rmse": {"value": 0.05}, "mapping_score_mean": {"value": 0.9}}
    (folder / "map_metrics.json").write_text(json.dumps(stored))
    # The map is scored again from its files: a trunk map turned by 0.3 deg.
    scenario = scenario_from_dict({**SMALL, "nav": {"localizer": "ndt"}, "seed": 2})
    layout = make_layout(scenario.orchard, world_rng(2))
    trellis, raw = trunk_map(layout, 0.3, np.zeros(2))
    write_pcd(folder / "trellis.pcd", trellis)
    write_pcd(folder / "raw.pcd", raw)
    rows = map_rows(sweep)
    assert len(rows) == 1 and rows[0]["seed"] == 2
    assert rows[0]["mapping_score_mean"] == 0.9  # kept from the stored metrics
    assert rows[0]["map_rmse"] != 0.05  # today's scoring, not the stored figure
    assert rows[0]["map_georef_yaw_deg"] == pytest.approx(0.3, abs=0.03)
    # A cached map whose cloud cannot be read: one line, exit 2, nothing written.
    (folder / "trellis.pcd").write_text("not a point cloud")
    out = tmp_path / "maps.csv"
    assert main([str(sweep), str(out)]) == 2
    assert not out.exists()
