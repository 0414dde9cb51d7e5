"""The GNSS/INS filter on synthetic, exactly consistent sensor streams (no simulator)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pymap3d
import pytest

from nav_stack.localization.gnss_ins_ekf import GnssInsEkf
from nav_stack.messages import (
    Extrinsics,
    FixQuality,
    GnssFix,
    ImuSample,
    NavContext,
    WheelOdometry,
)
from orchard_sim.scoring.integrity import NEES_GATE_2DOF

ORIGIN = (34.3, 108.07, 450.0)
FIELD = np.array([0.0, 2.8e-5, -4.4e-5])
LEVER = np.array([-0.30, 0.0, 0.45])
RADIUS, TPR = 0.165, 4096


def context() -> NavContext:
    return NavContext(
        ORIGIN,
        FIELD,
        Extrinsics(LEVER, np.array([1.0, 0.0, 0.0, 0.0])),
        Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])),
    )


def straight_drive(
    seconds: float,
    seed: int,
    gnss_until_s: float = np.inf,
    wrong_fix_at_s: float | None = None,
    yaw_rad: float = 0.4,
):
    """Stand 2 s, ramp to 1 m/s over 2 s, drive straight at heading ``yaw_rad``.

    Sensor noise at datasheet level; returns (messages in stamp order, truth function).
    """
    rng = np.random.default_rng(seed)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    heading = np.array([c, s, 0.0])
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def along(t: float) -> tuple[float, float, float]:  # distance, speed, acceleration
        if t < 2.0:
            return 0.0, 0.0, 0.0
        if t < 4.0:
            u = t - 2.0
            return (
                0.5 * (u - np.sin(np.pi * u / 2) * 2 / np.pi),
                0.5 * (1 - np.cos(np.pi * u / 2)),
                0.25 * np.pi * np.sin(np.pi * u / 2),
            )
        return 1.0 + (t - 4.0), 1.0, 0.0

    def truth(t: float) -> np.ndarray:
        return np.array([5.0, 3.0, 0.0]) + along(t)[0] * heading

    messages = []
    gyro_bias = np.array([0.002, -0.001, 0.003])
    for k in range(1, int(seconds * 200) + 1):
        t = k / 200
        a = along(t)[2]
        f = np.array([a, 0.0, 9.81]) + 2.3e-3 * np.sqrt(200) * rng.standard_normal(3)
        w = gyro_bias + 2.6e-4 * np.sqrt(200) * rng.standard_normal(3)
        m = rot.T @ FIELD + 3e-7 * rng.standard_normal(3)
        messages.append(ImuSample(t, f, w, m))
    for k in range(int(seconds * 50) + 1):
        t = k / 50
        ticks = np.full(4, int(along(t)[0] / (2 * np.pi * RADIUS) * TPR), dtype=np.int64)
        messages.append(WheelOdometry(t, ticks, TPR, RADIUS, 0.582))
    for k in range(1, int(min(seconds, gnss_until_s) * 10) + 1):
        t = k / 10
        antenna = truth(t) + rot @ LEVER + 0.015 * rng.standard_normal(3)
        if wrong_fix_at_s is not None and abs(t - wrong_fix_at_s) < 1e-9:
            antenna = antenna + np.array([0.0, 0.6, 0.0])
        lat, lon, h = pymap3d.enu2geodetic(*antenna, *ORIGIN)
        sigma = np.array([0.015, 0.015, 0.03])
        messages.append(GnssFix(t, lat, lon, h, FixQuality.RTK_FIXED, 20, sigma))
    messages.sort(key=lambda m: m.stamp_s)
    return messages, truth


def run(ekf: GnssInsEkf, messages, until_s: float = np.inf):
    for m in messages:
        if m.stamp_s > until_s:
            break
        ekf.update(m)
    return ekf.estimate()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_converges_to_centimetres_and_a_fraction_of_a_degree(seed: int) -> None:
    messages, truth = straight_drive(20.0, seed)
    ekf = GnssInsEkf(context())
    est = run(ekf, messages)
    assert est is not None and est.mode == "rtk"
    assert np.linalg.norm(est.position_m[:2] - truth(est.stamp_s)[:2]) < 0.03
    assert abs(np.degrees(est.yaw_rad - 0.4)) < 0.5
    # The gyro bias has been learnt (standstill and motion).
    np.testing.assert_allclose(ekf.bg, [0.002, -0.001, 0.003], atol=5e-4)


def test_a_wrong_fix_is_rejected_by_the_innovation_gate() -> None:
    messages, truth = straight_drive(12.0, 0, wrong_fix_at_s=10.0)
    ekf = GnssInsEkf(context())
    run(ekf, messages, until_s=9.99)
    rejected = ekf.rejected_fixes
    est = run(ekf, [m for m in messages if 9.99 < m.stamp_s <= 10.01])
    assert ekf.rejected_fixes == rejected + 1
    assert np.linalg.norm(est.position_m[:2] - truth(est.stamp_s)[:2]) < 0.03


def test_without_fixes_it_dead_reckons_then_says_it_is_lost() -> None:
    messages, truth = straight_drive(40.0, 1, gnss_until_s=10.0)
    ekf = GnssInsEkf(context(), lost_sigma_m=0.1)
    assert run(ekf, messages, until_s=10.0).mode == "rtk"
    est = run(ekf, [m for m in messages if 10.0 < m.stamp_s <= 12.0])
    assert est.mode == "dead_reckoning"
    # Wheels and the non-holonomic constraint hold it to decimetres over 2 s.
    assert np.linalg.norm(est.position_m[:2] - truth(12.0)[:2]) < 0.1
    est = run(ekf, [m for m in messages if m.stamp_s > 12.0])
    sigma = np.sqrt(max(est.covariance[0, 0], est.covariance[1, 1]))
    assert est.mode == "lost" and sigma > 0.1
    # Its sigma is honest: the error stays within three of them.
    assert np.linalg.norm(est.position_m[:2] - truth(est.stamp_s)[:2]) < 3.0 * sigma


def test_with_no_fix_at_all_there_is_no_estimate() -> None:
    messages, _ = straight_drive(5.0, 0, gnss_until_s=0.0)
    ekf = GnssInsEkf(context())
    assert run(ekf, messages) is None
    assert ekf.mode == "lost"


def _replace(messages, kind, start_s: float, end_s: float, change):
    """``messages`` with those of ``kind`` stamped in [start_s, end_s) passed through ``change``."""
    out, last = [], None
    for m in messages:
        if isinstance(m, kind) and start_s <= m.stamp_s < end_s:
            m = change(m, last)
        elif isinstance(m, kind):
            last = m
        out.append(m)
    return out


def _frozen(m, last):
    """The last message before the window again, with ``m``'s stamp (a hung driver)."""
    return dataclasses.replace(last, stamp_s=m.stamp_s)


def test_a_frozen_imu_makes_it_lost_at_once_and_it_comes_back_after() -> None:
    messages, truth = straight_drive(16.0, 0)
    messages = _replace(messages, ImuSample, 10.0, 11.0, _frozen)
    ekf = GnssInsEkf(context())
    assert run(ekf, messages, until_s=10.0).mode == "rtk"
    during = run(ekf, [m for m in messages if 10.0 < m.stamp_s <= 10.2])
    # Lost 0.1 s in (imu_timeout_s), and said at the time of the latest message.
    assert during.mode == "lost" and during.stamp_s == pytest.approx(10.2)
    assert ekf._frozen.repeats == 41  # 10.000, 10.005, ..., 10.200 s
    est = run(ekf, [m for m in messages if 10.2 < m.stamp_s <= 12.0])
    assert est.mode == "rtk"
    assert np.linalg.norm(est.position_m[:2] - truth(est.stamp_s)[:2]) < 0.05


def test_a_frozen_fix_is_not_taken_and_ends_the_mode() -> None:
    messages, truth = straight_drive(14.0, 0)
    messages = _replace(messages, GnssFix, 10.0, 12.0, _frozen)
    ekf = GnssInsEkf(context())
    run(ekf, messages, until_s=10.0)
    accepted = ekf.accepted_fixes
    est = run(ekf, [m for m in messages if 10.0 < m.stamp_s <= 11.9])
    assert ekf.accepted_fixes == accepted and ekf.rejected_fixes == 0  # dropped, not gated
    assert est.mode == "dead_reckoning"
    assert np.linalg.norm(est.position_m[:2] - truth(est.stamp_s)[:2]) < 0.1


def test_a_gyro_knock_is_replaced_not_integrated() -> None:
    messages, _ = straight_drive(14.0, 0)

    def knock(m, last):  # 2 rad/s about z for 0.1 s: 11.5 deg of heading if integrated
        return dataclasses.replace(
            m, angular_velocity_radps=m.angular_velocity_radps + np.array([0, 0, 2])
        )

    ekf = GnssInsEkf(context())
    est = run(ekf, _replace(messages, ImuSample, 10.0, 10.1, knock), until_s=10.2)
    assert ekf.imu_spikes == 20
    assert abs(np.degrees(est.yaw_rad - 0.4)) < 0.5
    clean = GnssInsEkf(context(), gyro_spike_radps=1e9)  # the filter without the check
    assert (
        abs(
            np.degrees(
                run(clean, _replace(messages, ImuSample, 10.0, 10.1, knock), 10.2).yaw_rad - 0.4
            )
        )
        > 5.0
    )


@pytest.mark.parametrize("fault", ["stuck", "frozen"])
def test_encoders_that_stop_counting_are_not_believed(fault: str) -> None:
    # One encoder stuck (its side's two wheels disagree), or the whole stream frozen (all
    # four say standstill while the robot drives at 1 m/s): 3 s of it, no GNSS since 9 s.
    messages, truth = straight_drive(14.0, 1, gnss_until_s=9.0)

    def broken(m, last):
        ticks = last.ticks.copy()
        if fault == "stuck":
            ticks, ticks[2] = m.ticks.copy(), last.ticks[2]
        return dataclasses.replace(m, ticks=ticks)

    messages = _replace(messages, WheelOdometry, 10.0, 13.0, broken)
    ekf = GnssInsEkf(context())
    est = run(ekf, messages, until_s=13.0)
    assert est.mode == "dead_reckoning"
    assert ekf.wheel_speeds_refused >= 0.9 * 3.0 * 50
    # The IMU and the non-holonomic constraint carry it: centimetres over 3 s, 4 s unaided.
    assert np.linalg.norm(est.position_m[:2] - truth(13.0)[:2]) < 0.15
    if fault == "frozen":  # the filter that takes what the counts say stops with them
        blind = run(GnssInsEkf(context(), wheel_gate_mps=None), messages, until_s=13.0)
        assert np.linalg.norm(blind.position_m[:2] - truth(13.0)[:2]) > 1.0


def _set_down(m, last):
    """A robot set down on a slope: it rolls 0.6 deg over its first 0.3 s (2 deg/s), then
    stands still, tilted; its wheels do not turn (the rocking measured in the simulator
    before it let the robot settle, orchard_sim.sim.loop)."""
    rate = 0.035 if m.stamp_s < 0.3 else 0.0
    roll = 0.035 * min(m.stamp_s, 0.3)
    f = m.specific_force_mps2
    tilted = np.array([f[0], f[1] + 9.81 * np.sin(roll), f[2] - 9.81 * (1 - np.cos(roll))])
    return dataclasses.replace(
        m,
        specific_force_mps2=tilted,
        angular_velocity_radps=m.angular_velocity_radps + np.array([rate, 0.0, 0.0]),
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_an_alignment_waits_until_the_imu_is_still_not_only_the_wheels(seed: int) -> None:
    messages, _ = straight_drive(3.0, seed)
    messages = _replace(messages, ImuSample, 0.0, 3.0, _set_down)
    ekf = GnssInsEkf(context())
    assert run(ekf, messages, until_s=1.25) is None  # the rocking is in every 1 s window
    assert run(ekf, [m for m in messages if 1.25 < m.stamp_s <= 2.0]) is not None
    # The gyro bias is the standstill's (true x bias 0.002 rad/s), not the rocking's mean.
    assert abs(ekf.bg[0] - 0.002) < 5e-4
    # Without the IMU's say the rocking's 0.035 rad/s x 0.3 s is averaged into the bias.
    blind = GnssInsEkf(context(), standstill_sigmas=None)
    assert run(blind, messages, until_s=1.05) is not None
    assert abs(blind.bg[0] - 0.002) > 5e-3


def _float_off(m, last):
    """A float fix 0.4 m east of the RTK one, reporting 0.15 m (float error is correlated:
    it stays for the whole float spell)."""
    e, n, u = pymap3d.geodetic2enu(m.latitude_deg, m.longitude_deg, m.height_m, *ORIGIN)
    lat, lon, h = pymap3d.enu2geodetic(e + 0.4, n, u, *ORIGIN)
    sigma = np.array([0.15, 0.15, 0.3])
    return dataclasses.replace(
        m,
        latitude_deg=lat,
        longitude_deg=lon,
        height_m=h,
        quality=FixQuality.RTK_FLOAT,
        sigma_enu_m=sigma,
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_the_first_fixed_fixes_after_a_float_spell_do_not_mislead(seed: int) -> None:
    # 30 s of float fixes 0.4 m off: the estimate follows them (slowly: the IMU and wheels
    # hold it to a centimetre). The fixed fixes after move it by the filter's gain only (it
    # took the float error for white noise it had averaged away), so that error stays in it
    # for a while, and the stated covariance must say so until it is gone. It fell to the
    # fixed fixes' few centimetres at once: NEES 30-31 at the first fixed fix (misleading:
    # past the 99.9 % region, 13.8), seeds 0 / 1. Measured: at most 1.7 / 1.5.
    messages, truth = straight_drive(44.0, seed)
    messages = _replace(messages, GnssFix, 10.0, 40.0, _float_off)
    ekf = GnssInsEkf(context())
    before = run(ekf, messages, until_s=39.95)
    assert before.position_m[0] - truth(before.stamp_s)[0] > 0.2  # it followed them
    nees = []
    for m in (m for m in messages if 39.95 < m.stamp_s <= 41.0):
        ekf.update(m)
        if isinstance(m, GnssFix):
            est = ekf.estimate()
            error = est.position_m[:2] - truth(est.stamp_s)[:2]
            nees.append(float(error @ np.linalg.solve(est.covariance[:2, :2], error)))
    assert len(nees) == 11
    assert max(nees) < NEES_GATE_2DOF, nees
