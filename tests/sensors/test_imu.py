"""IMU: gravity and biases at rest, recoverable motion, Allan slopes, six-position calibration."""

from __future__ import annotations

import numpy as np
import pytest

from nav_stack.geometry import quat_to_matrix
from orchard_sim.config import ImuConfig
from orchard_sim.sensors.imu import ImuErrorModel
from orchard_sim.sensors.imu_calibration import GRAVITY_MPS2, six_position_calibration
from orchard_sim.sensors.noise import NoiseChain, RandomWalkBias, WhiteNoise, allan_deviation
from tests.sensors.stubs import drive_open_loop

QUIET = {
    "accel_noise_density": 0.0,
    "gyro_noise_density": 0.0,
    "accel_bias_random_walk": 0.0,
    "gyro_bias_random_walk": 0.0,
    "accel_turn_on_bias_sd": 0.0,
    "gyro_turn_on_bias_sd": 0.0,
    "accel_scale_sd": 0.0,
    "gyro_scale_sd": 0.0,
    "accel_fixed_error_sd": 0.0,
    "gyro_fixed_error_sd": 0.0,
    "magnetometer_noise_t": 0.0,
}


def drive_with_imu(imu: dict, commands: list[tuple[float, float, float]]):
    """IMU samples, ground truth and the IMU sensor of an open-loop drive."""
    suite, truth = drive_open_loop({"imu": imu}, commands)
    return suite.log.readings["imu"], truth, suite.sensors[0]


def test_at_rest_the_imu_reads_gravity_and_its_biases() -> None:
    cfg = ImuConfig(accel_bias_random_walk=0.0, gyro_bias_random_walk=0.0)
    samples, _, imu = drive_with_imu(cfg.model_dump(exclude={"enabled"}), [(3.0, 0.0, 0.0)])
    # After the robot has settled on its suspension (1 s).
    accel = np.array([s.specific_force_mps2 for s in samples[200:]])
    gyro = np.array([s.angular_velocity_radps for s in samples[200:]])
    errors = imu.errors
    expected_accel = (
        errors.unit.accel_scale * np.array([0.0, 0.0, GRAVITY_MPS2])
        + errors.unit.accel_fixed_error_mps2
        + errors.accel_turn_on.bias
    )
    expected_gyro = errors.unit.gyro_fixed_error_radps + errors.gyro_turn_on.bias
    # 400 samples of white noise: the mean is within 4 SD of its standard error.
    accel_se = cfg.accel_noise_density * np.sqrt(cfg.rate_hz / len(accel))
    gyro_se = cfg.gyro_noise_density * np.sqrt(cfg.rate_hz / len(gyro))
    np.testing.assert_allclose(accel.mean(axis=0), expected_accel, atol=4 * accel_se + 1e-3)
    np.testing.assert_allclose(gyro.mean(axis=0), expected_gyro, atol=4 * gyro_se)
    assert accel.std(axis=0) == pytest.approx(cfg.accel_noise_density * np.sqrt(200), rel=0.15)


def test_a_noise_free_imu_integrates_back_to_the_motion() -> None:
    samples, truth, _ = drive_with_imu(
        QUIET, [(1.0, 0.0, 0.0), (3.0, 1.0, 0.0), (4.0, 0.6, 0.5), (2.0, 0.0, 1.0)]
    )
    # Strapdown from the true state at 1 s (settled), Euler steps of 5 ms.
    t_imu = np.array([s.stamp_s for s in samples])
    first = int(np.searchsorted(t_imu, 1.0 - 1e-9)) + 1
    k = int(np.searchsorted(truth.time_s, 1.0 - 1e-9))
    rotation = quat_to_matrix(truth.quat_wxyz[k])
    velocity = truth.linear_velocity_mps[k].copy()
    dt = 1.0 / 200.0
    for s in samples[first:]:
        w, f = s.angular_velocity_radps, s.specific_force_mps2
        mid = rotation @ _rotation(0.5 * w * dt)  # attitude at the middle of the interval
        velocity += (mid @ f - np.array([0, 0, GRAVITY_MPS2])) * dt
        rotation = rotation @ _rotation(w * dt)
    end = len(truth.time_s) - 1
    true_rotation = quat_to_matrix(truth.quat_wxyz[end])
    cos_angle = (np.trace(rotation.T @ true_rotation) - 1) / 2
    angle_error = np.degrees(np.arccos(np.clip(cos_angle, -1, 1)))
    # 9 s of driving, arcs and a spin: attitude within 0.2 deg, velocity within 3 cm/s.
    assert angle_error < 0.2
    assert np.linalg.norm(velocity - truth.linear_velocity_mps[end]) < 0.03
    assert truth.yaw_rad()[end] - truth.yaw_rad()[k] > 3.0  # more than half a turn


def _rotation(rotation_vector: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(rotation_vector)
    if angle == 0.0:
        return np.eye(3)
    a = rotation_vector / angle
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@pytest.mark.parametrize("seed", [0, 1])
def test_allan_deviation_slopes_match_the_configured_densities(seed: int) -> None:
    rate = 200.0
    rng = np.random.default_rng(seed)
    white = NoiseChain([WhiteNoise(2.6e-4)])
    samples = np.array([white.apply(np.zeros(1), 1 / rate, rng)[0] for _ in range(120_000)])
    taus = np.array([0.05, 0.1, 0.5, 1.0, 5.0])
    adev = allan_deviation(samples, 1 / rate, taus)
    slope = np.polyfit(np.log(taus), np.log(adev), 1)[0]
    assert slope == pytest.approx(-0.5, abs=0.05)
    # White noise: sigma(tau) = N / sqrt(tau), so sigma at 1 s is the density N.
    assert adev[3] == pytest.approx(2.6e-4, rel=0.1)

    # Rate random walk at 10 Hz for 2.8 h: sigma(tau) = K sqrt(tau / 3).
    walk = RandomWalkBias(3.0e-5, size=1)
    walk.reset(rng)
    drift = np.array([walk.apply(np.zeros(1), 0.1, rng)[0] for _ in range(100_000)])
    long_taus = np.array([10.0, 20.0, 50.0, 100.0])
    adev_walk = allan_deviation(drift, 0.1, long_taus)
    slope_walk = np.polyfit(np.log(long_taus), np.log(adev_walk), 1)[0]
    assert slope_walk == pytest.approx(0.5, abs=0.1)
    k_est = np.median(adev_walk * np.sqrt(3.0 / long_taus))
    assert k_est == pytest.approx(3.0e-5, rel=0.2)


@pytest.mark.parametrize("unit_seed", [0, 1, 2])
def test_six_position_calibration_recovers_scale_and_offset(unit_seed: int) -> None:
    result = six_position_calibration(ImuConfig(unit_seed=unit_seed), 10.0, seed=unit_seed)
    # The errors to find are 0.25 % (scale) and 5 cm/s^2 (offset) SD; over 60 s the bias
    # random walk (4e-4 m/s^3/sqrt(Hz)) moves ~3 mm/s^2, white noise averages to < 1 mm/s^2.
    assert np.abs(result.offset_error_mps2).max() < 0.006
    assert np.abs(result.scale_error).max() < 6e-4
    assert np.abs(result.offset_true_mps2).max() > 0.01  # there was something to find


def test_the_unit_errors_are_the_units_own() -> None:
    a, b = ImuErrorModel(ImuConfig(unit_seed=4)), ImuErrorModel(ImuConfig(unit_seed=4))
    c = ImuErrorModel(ImuConfig(unit_seed=5))
    np.testing.assert_array_equal(a.unit.accel_scale, b.unit.accel_scale)
    assert not np.array_equal(a.unit.accel_scale, c.unit.accel_scale)
