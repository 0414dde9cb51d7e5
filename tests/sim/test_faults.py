"""Scheduled faults: each one shows in the sensor stream, and only where it is scheduled."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from nav_stack.geometry import wrap_angle
from nav_stack.messages import FixQuality, GnssFix, ImuSample, LidarScan
from orchard_sim.config import ScenarioError, scenario_from_dict
from orchard_sim.harness.prior_map import mapping_scenario
from orchard_sim.harness.session import Session, start_pose
from orchard_sim.robot.drive import Twist
from orchard_sim.sensors.lidar import LidarLabels
from orchard_sim.world import make_layout

TINY: dict[str, Any] = {
    "name": "faults",
    "orchard": {"n_rows": 3, "trees_per_row": 6, "missing_tree_probability": 0.0},
    "sensors": {"lidar": {"columns": 360}},
}
START_S, END_S = 0.6, 1.2
"""Every windowed fault of these tests acts on readings sampled in [0.6, 1.2) s."""


def _window(kind: str, **extra: Any) -> dict[str, Any]:
    return {"kind": kind, "start_s": START_S, "duration_s": END_S - START_S, **extra}


def _drive(faults: list[dict[str, Any]], seconds: float = 2.0) -> tuple[dict, dict, Session]:
    """Drive at 0.5 m/s for ``seconds``: readings and truths by sensor, and the session."""
    scenario = scenario_from_dict({**TINY, "faults": faults})
    layout = make_layout(scenario.orchard, np.random.default_rng(0))
    session = Session(scenario, layout, start_pose(layout, scenario))
    try:
        for _ in range(round(seconds * scenario.sim.control_rate_hz)):
            session.step(Twist(0.5, 0.0))
    finally:
        session.close()
    return session.suite.log.readings, session.suite.log.truth, session


@pytest.fixture(scope="module")
def clean() -> tuple[dict, dict, Session]:
    return _drive([])


def _sampled_s(readings: list[Any]) -> np.ndarray:
    """When each reading was sampled: its stamp (a LiDAR sweep's is its start: its end)."""
    return np.array([r.stamp_s + getattr(r, "sweep_duration_s", 0.0) for r in readings])


def _in_window(readings: list[Any]) -> np.ndarray:
    stamps = _sampled_s(readings)
    return (stamps >= START_S - 1e-9) & (stamps < END_S - 1e-9)


def _same(a: Any, b: Any) -> bool:
    """Every field equal (NaN equal to NaN), the believed extrinsics aside."""

    def equal(x: Any, y: Any) -> bool:
        if x is None or y is None:
            return x is y
        x, y = np.asarray(x), np.asarray(y)
        return np.array_equal(x, y, equal_nan=x.dtype.kind == "f")

    fields = (f for f in a.__dataclass_fields__ if f != "extrinsics")
    return all(equal(getattr(a, f), getattr(b, f)) for f in fields)


def test_lidar_blackout_and_blocked_sector(clean) -> None:
    readings, truths, _ = _drive(
        [
            _window("lidar_blackout"),
            {
                **_window("lidar_sector", azimuth_deg=90.0, width_deg=60.0),
                "start_s": END_S,
                "duration_s": 0.5,
            },
        ]
    )
    scans: list[LidarScan] = readings["lidar"]
    clean_scans: list[LidarScan] = clean[0]["lidar"]
    assert len(scans) == len(clean_scans)
    stamps = _sampled_s(scans)
    dark = _in_window(scans)
    sector = (stamps >= END_S - 1e-9) & (stamps < END_S + 0.5 - 1e-9)
    assert dark.sum() == 6 and sector.sum() == 5  # 10 Hz
    for k, (scan, ref, labels) in enumerate(zip(scans, clean_scans, truths["lidar"], strict=True)):
        assert isinstance(labels, LidarLabels)
        assert len(labels.category) == len(scan.range_m)  # what each kept point hit
        if dark[k]:
            assert len(scan.points_m) == 0
        elif sector[k]:
            off = np.degrees(np.abs(wrap_angle(scan.azimuth_rad - np.radians(90.0))))
            assert np.all(off > 30.0)
            blocked = np.degrees(np.abs(wrap_angle(ref.azimuth_rad - np.radians(90.0)))) <= 30.0
            assert blocked.sum() > 100  # the sector had returns to lose
            assert len(scan.range_m) == len(ref.range_m) - blocked.sum()
        else:
            assert _same(scan, ref)


def test_imu_spike_and_bias_step_add_their_offsets(clean) -> None:
    spike = (15.0, -3.0, 0.0)
    step = (0.0, 0.0, 0.02)
    readings, _, _ = _drive(
        [
            _window("imu_spike", accel_mps2=spike, gyro_radps=(0.5, 0.0, 0.0)),
            {"kind": "imu_bias_step", "start_s": END_S, "gyro_radps": step},
        ]
    )
    imu: list[ImuSample] = readings["imu"]
    ref: list[ImuSample] = clean[0]["imu"]
    assert len(imu) == len(ref) == 400
    spiked = _in_window(imu)
    stepped = np.array([s.stamp_s for s in imu]) >= END_S - 1e-9
    force = np.array([s.specific_force_mps2 for s in imu]) - [s.specific_force_mps2 for s in ref]
    rate = np.array([s.angular_velocity_radps for s in imu]) - [
        s.angular_velocity_radps for s in ref
    ]
    np.testing.assert_allclose(force[spiked], np.tile(spike, (spiked.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(rate[spiked], np.tile((0.5, 0, 0), (spiked.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(rate[stepped], np.tile(step, (stepped.sum(), 1)), atol=1e-12)
    untouched = ~spiked & ~stepped  # 5, 10, ..., 595 ms
    assert untouched.sum() == 119 and not force[untouched].any() and not rate[untouched].any()


def test_a_stuck_encoder_stops_counting_and_its_missed_counts_stay_missed(clean) -> None:
    readings, _, _ = _drive([_window("encoder_stuck", wheel="rear_left")])
    ticks = np.array([w.ticks for w in readings["wheel_odometry"]])
    ref = np.array([w.ticks for w in clean[0]["wheel_odometry"]])
    window = _in_window(readings["wheel_odometry"])
    np.testing.assert_array_equal(ticks[:, [0, 1, 3]], ref[:, [0, 1, 3]])
    k = np.flatnonzero(window)
    before = k[0] - 1
    assert np.all(ticks[k, 2] == ticks[before, 2])  # stuck: no count in the window
    missed = ref[k[-1], 2] - ref[before, 2]
    assert missed > 100  # it rolled ~0.3 m meanwhile (4096 counts a turn)
    np.testing.assert_array_equal(ticks[k[-1] + 1 :, 2], ref[k[-1] + 1 :, 2] - missed)
    np.testing.assert_array_equal(ticks[: before + 1], ref[: before + 1])


def test_a_frozen_stream_repeats_its_last_message_with_fresh_stamps(clean) -> None:
    readings, _, _ = _drive([_window("frozen", sensor="imu")])
    imu: list[ImuSample] = readings["imu"]
    ref: list[ImuSample] = clean[0]["imu"]
    window = _in_window(imu)
    k = np.flatnonzero(window)
    last = ref[k[0] - 1]
    for j in k:
        assert imu[j].stamp_s == ref[j].stamp_s  # fresh stamps
        np.testing.assert_array_equal(imu[j].specific_force_mps2, last.specific_force_mps2)
        np.testing.assert_array_equal(imu[j].angular_velocity_radps, last.angular_velocity_radps)
    assert not np.array_equal(ref[k[-1]].specific_force_mps2, last.specific_force_mps2)
    assert all(_same(imu[j], ref[j]) for j in np.flatnonzero(~window))


def test_gnss_outage_and_lost_corrections_act_in_the_receiver(clean) -> None:
    readings, truths, session = _drive(
        [_window("gnss_outage"), {**_window("rtk_lost"), "start_s": END_S, "duration_s": 0.5}],
        seconds=14.0,
    )
    fixes: list[GnssFix] = readings["gnss"]
    stamps = np.array([f.stamp_s for f in fixes])
    quality = np.array([f.quality for f in fixes])
    outage = _in_window(fixes)
    no_rtk = (stamps >= END_S - 1e-9) & (stamps < END_S + 0.5 - 1e-9)
    assert outage.sum() == 6 and no_rtk.sum() == 5
    assert np.all(quality[outage] == FixQuality.NONE)
    assert all(f.satellites_used == 0 and np.isnan(f.latitude_deg) for f in np.array(fixes)[outage])
    assert np.all(quality[no_rtk] == FixQuality.SINGLE)
    error = np.array([t.error_enu_m for t in truths["gnss"]])
    assert np.all(np.hypot(*error[no_rtk, :2].T) > 0.0)
    assert np.mean(np.hypot(*error[no_rtk, :2].T)) > 0.1  # standalone: decimetres and more
    # Corrections back: the receiver needs its time to fix again (ideal: time_to_fix_s).
    back = stamps >= END_S + 0.5 - 1e-9
    fixed_again = stamps[back & (quality == FixQuality.RTK_FIXED)]
    time_to_fix = session.suite.scenario.sensors.gnss.time_to_fix_s  # drawn within 0.5-1.5x
    assert len(fixed_again)
    assert 0.5 * time_to_fix - 0.1 <= fixed_again[0] - (END_S + 0.5) <= 1.5 * time_to_fix + 0.1
    assert np.all(quality[stamps < START_S - 1e-9] == FixQuality.RTK_FIXED)
    ref = clean[0]["gnss"]
    assert all(_same(a, b) for a, b in zip(fixes[:5], ref[:5], strict=True))


def test_a_kidnap_moves_the_robot_in_its_own_frame_and_no_sensor_feels_it(clean) -> None:
    readings, _, session = _drive(
        [{"kind": "kidnap", "start_s": 1.0, "offset_m": [0.0, 1.5], "yaw_deg": 20.0}]
    )
    truth = session.sim.truth()
    ref_truth = clean[2].sim.truth()
    k = int(np.searchsorted(truth.time_s, 1.0 + 1e-9))  # the first sample after the move
    np.testing.assert_array_equal(truth.position_m[:k], ref_truth.position_m[:k])
    yaw = ref_truth.yaw_rad()[k - 1]
    jump = truth.position_m[k, :2] - ref_truth.position_m[k, :2]
    left = np.array([-np.sin(yaw), np.cos(yaw)])
    assert jump @ left == pytest.approx(1.5, abs=0.05)  # 1.5 m to the left, less the turn
    assert np.degrees(truth.yaw_rad()[k] - ref_truth.yaw_rad()[k]) == pytest.approx(20.0, abs=1.0)

    # The IMU feels nothing out of the ordinary: no harder a jolt than driving off gives.
    def jolt(imu: list[ImuSample]) -> float:
        return float(np.max(np.abs([s.specific_force_mps2[:2] for s in imu])))

    assert jolt(readings["imu"]) < jolt(clean[0]["imu"]) + 0.5


def test_fault_values_are_checked_and_the_mapping_day_has_none() -> None:
    with pytest.raises(ScenarioError, match=r"faults\.0\.lidar_sector\.width_deg"):
        scenario_from_dict({**TINY, "faults": [_window("lidar_sector", width_deg=400.0)]})
    with pytest.raises(ScenarioError, match="camera, which is not enabled"):
        scenario_from_dict({**TINY, "faults": [_window("frozen", sensor="camera")]})
    with pytest.raises(ScenarioError, match=r"faults\.0\.kidnap\.offset_m"):
        scenario_from_dict({**TINY, "faults": [{"kind": "kidnap", "start_s": 1.0}]})
    with pytest.raises(ScenarioError, match=r"faults\.0\.imu_spike\.start_s"):
        scenario_from_dict({**TINY, "faults": [{"kind": "imu_spike", "start_s": -1.0}]})
    scenario = scenario_from_dict({**TINY, "faults": [_window("gnss_outage")]})
    assert mapping_scenario(scenario).faults == ()
