"""NEES, misleading estimates and the faults' timings, on tracks whose answers are known."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from orchard_sim.scoring.integrity import NEES_GATE_2DOF, horizontal_nees, integrity_metrics
from orchard_sim.scoring.navigation import EstimateTrack
from orchard_sim.sim.truth import GroundTruth


def _truth(n: int = 1001, dt: float = 0.02) -> GroundTruth:
    t = np.arange(n) * dt
    position = np.column_stack([t, 0.5 * t, np.zeros(n)])
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    zeros = np.zeros((n, 3))
    return GroundTruth(t, position, quat, zeros, zeros, zeros, np.zeros((n, 4)))


def _track(
    truth: GroundTruth, error_xy: np.ndarray, sd_m: np.ndarray | float, modes: np.ndarray
) -> EstimateTrack:
    n = len(truth)
    position = truth.position_m.copy()
    position[:, :2] += error_xy
    cov = np.zeros((n, 6, 6))
    cov[:, 0, 0] = cov[:, 1, 1] = np.broadcast_to(np.asarray(sd_m, dtype=float) ** 2, n)
    cov[:, 2, 2] = 1.0
    return EstimateTrack(truth.time_s, position, truth.quat_wxyz, modes, cov)


def test_nees_of_errors_drawn_from_the_stated_covariance_averages_two() -> None:
    truth = _truth(20001)
    rng = np.random.default_rng(0)
    sd = rng.uniform(0.01, 0.5, len(truth))
    error = rng.normal(size=(len(truth), 2)) * sd[:, None]
    modes = np.array(["rtk"] * len(truth), dtype=object)
    metrics = integrity_metrics(truth, _track(truth, error, sd, modes))
    # Mean of chi-square(2) over 20001 draws: 2 +- 3 * 2 / sqrt(20001).
    assert metrics["loc_nees"].value == pytest.approx(2.0, abs=0.05)
    assert metrics["loc_misleading_fraction"].value == pytest.approx(1e-3, abs=5e-4)
    # A correlated 2x2 covariance: NEES is e^T P^-1 e, not a per-axis sum.
    track = _track(truth, error, sd, modes)
    cov = track.covariance.copy()
    cov[:, 0, 1] = cov[:, 1, 0] = 0.5 * sd**2
    skewed = EstimateTrack(track.time_s, track.position_m, track.quat_wxyz, modes, cov)
    e = error[7]
    p = cov[7, :2, :2]
    assert horizontal_nees(truth, skewed)[7] == pytest.approx(e @ np.linalg.solve(p, e))


def test_an_over_confident_localizer_is_misleading_and_lost_estimates_claim_nothing() -> None:
    truth = _truth()
    n = len(truth)
    error = np.tile([0.3, 0.0], (n, 1))  # 30 cm off ...
    modes = np.array(["lidar"] * n, dtype=object)
    modes[n // 2 :] = "lost"
    metrics = integrity_metrics(truth, _track(truth, error, 0.02, modes))  # ... claiming 2 cm
    assert metrics["loc_nees"].value == pytest.approx((0.3 / 0.02) ** 2)
    assert metrics["loc_misleading_fraction"].value == 1.0
    assert metrics["loc_silent_error"].value == pytest.approx(0.3)
    honest = integrity_metrics(truth, _track(truth, error, 0.3, modes))
    assert honest["loc_nees"].value == pytest.approx(1.0)
    assert honest["loc_misleading_fraction"].value == 0.0
    assert honest["loc_silent_error"].value == 0.0
    assert np.isnan(
        integrity_metrics(truth, _track(truth, error, 0.3, modes.copy() * 0 + "lost"))[
            "loc_nees"
        ].value
    )


def test_a_fault_is_detected_at_the_mode_change_and_recovered_when_consistent_again() -> None:
    truth = _truth()  # 20 s at 50 Hz
    n, t = len(truth), truth.time_s
    fault = SimpleNamespace(kind="lidar_blackout", start_s=5.0, end_s=9.0)
    modes = np.array(["lidar"] * n, dtype=object)
    error = np.zeros((n, 2))
    sd = np.full(n, 0.05)
    # Undetected for 1.5 s while the error grows past what 5 cm can cover, then dead
    # reckoning with an honest sigma; back to lidar 0.5 s after the fault ends, and 1 s more
    # until the error is inside the covariance again.
    error[:, 0] = np.where(t >= 5.0, np.minimum(t - 5.0, 10.5 - 5.0) * 0.2, 0.0)
    error[t >= 10.5, 0] = np.maximum(1.1 - (t[t >= 10.5] - 10.5) * 1.0, 0.0)
    modes[(t >= 6.5) & (t < 9.5)] = "dead_reckoning"
    sd[(t >= 6.5) & (t < 9.5)] = 2.0
    metrics = integrity_metrics(truth, _track(truth, error, sd, modes), [fault])
    assert metrics["fault0_lidar_blackout_detect_s"].value == pytest.approx(1.5, abs=0.021)
    # Back in lidar at 9.5 s but 0.9 m off with 5 cm sigma; within 3.72 sigma once the error
    # is under 0.186 m: at 10.5 + (1.1 - 0.186) s.
    bound = np.sqrt(NEES_GATE_2DOF) * 0.05
    assert metrics["fault0_lidar_blackout_recover_s"].value == pytest.approx(
        10.5 + 1.1 - bound - 9.0, abs=0.021
    )
    # Silent: the error before detection (up to 0.3 m at 6.5 s) and after returning to lidar
    # (up to 1.1 m at 10.5 s); not the dead-reckoning stretch, whose sigma covered it.
    assert metrics["fault0_lidar_blackout_silent_error"].value == pytest.approx(1.1, abs=1e-6)
    # Misleading from the first epoch the error passed 3.72 x 5 cm (5.93 s) until detected at
    # 6.5 s, and from 9.5 s until recovered.
    first = 5.0 + bound / 0.2
    assert metrics["fault0_lidar_blackout_misleading_s"].value == pytest.approx(
        (6.5 - first) + (10.5 + 1.1 - bound - 9.5), abs=0.05
    )
    # Back in lidar and consistent, but stating ten times the sigma it had: not recovered.
    inflated = sd.copy()
    inflated[t >= 9.5] = 1.5
    assert np.isnan(
        integrity_metrics(truth, _track(truth, error, inflated, modes), [fault])[
            "fault0_lidar_blackout_recover_s"
        ].value
    )
    # A mode change 10 s after a fault's end is not its detection.
    late = SimpleNamespace(kind="gnss_outage", start_s=1.0, end_s=2.0)
    assert integrity_metrics(truth, _track(truth, error, sd, modes), [late])[
        "fault0_gnss_outage_detect_s"
    ].value == pytest.approx(5.5, abs=0.021)
    never = SimpleNamespace(kind="gnss_outage", start_s=1.0, end_s=2.0)
    steady = np.array(["lidar"] * n, dtype=object)
    quiet = integrity_metrics(truth, _track(truth, np.zeros((n, 2)), 0.05, steady), [never])
    assert np.isnan(quiet["fault0_gnss_outage_detect_s"].value)
    assert quiet["fault0_gnss_outage_recover_s"].value == pytest.approx(0.0, abs=0.021)
    assert quiet["fault0_gnss_outage_silent_error"].value == 0.0


def test_what_goes_wrong_in_a_faults_aftermath_is_the_faults() -> None:
    # A 0.1 s gyro knock at 5 s: the next estimates are still right, but the heading it left
    # walks the position off from 6 s to 8 s (misleading while 5 cm is claimed), then a fix
    # pulls it back. The fault is recovered at 8 s, not at its end, and costs those 2 s.
    truth = _truth()  # 20 s at 50 Hz
    n, t = len(truth), truth.time_s
    knock = SimpleNamespace(kind="imu_spike", start_s=5.0, end_s=5.1)
    modes = np.array(["rtk"] * n, dtype=object)
    error = np.zeros((n, 2))
    walking = (t >= 6.0) & (t < 8.0)
    error[walking, 0] = 0.5
    metrics = integrity_metrics(truth, _track(truth, error, 0.05, modes), [knock])
    assert metrics["fault0_imu_spike_recover_s"].value == pytest.approx(8.0 - 5.1, abs=0.021)
    assert metrics["fault0_imu_spike_misleading_s"].value == pytest.approx(2.0, abs=0.021)
    assert metrics["fault0_imu_spike_silent_error"].value == pytest.approx(0.5)
    assert np.isnan(metrics["fault0_imu_spike_detect_s"].value)
    # Past the aftermath (10 s after the end) an error is no longer the knock's.
    late = error.copy()
    late[walking] = 0.0
    late[(t >= 16.0) & (t < 17.0), 0] = 0.5
    quiet = integrity_metrics(truth, _track(truth, late, 0.05, modes), [knock])
    assert quiet["fault0_imu_spike_recover_s"].value == pytest.approx(0.0, abs=0.021)
    assert quiet["fault0_imu_spike_misleading_s"].value == 0.0
