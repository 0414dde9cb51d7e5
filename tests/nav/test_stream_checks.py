"""The checks every localizer makes on its inputs: frozen streams, encoder counts."""

from __future__ import annotations

import dataclasses

import numpy as np

from nav_stack.localization.frozen import FrozenStreams
from nav_stack.messages import FixQuality, GnssFix, ImuSample, WheelOdometry
from nav_stack.odometry import forward_speed_mps

TPR, RADIUS = 4096, 0.165
TICK_M = 2 * np.pi * RADIUS / TPR


def _wheels(stamp_s: float, travel_m: list[float]) -> WheelOdometry:
    ticks = np.round(np.asarray(travel_m) / TICK_M).astype(np.int64)
    return WheelOdometry(stamp_s, ticks, TPR, RADIUS, 0.582)


def test_a_repeat_is_told_from_a_reading() -> None:
    rng = np.random.default_rng(0)
    frozen = FrozenStreams()
    sample = ImuSample(0.0, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    fresh = ImuSample(0.005, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    assert not frozen.is_repeat(sample) and not frozen.is_repeat(fresh)
    assert frozen.is_repeat(dataclasses.replace(fresh, stamp_s=0.010))
    assert frozen.is_repeat(dataclasses.replace(fresh, stamp_s=0.015))
    # One axis differing in its last bit is a reading.
    force = fresh.specific_force_mps2.copy()
    force[2] = np.nextafter(force[2], np.inf)
    assert not frozen.is_repeat(dataclasses.replace(fresh, stamp_s=0.02, specific_force_mps2=force))
    # Streams are told apart by kind; fixes without a solution all look alike and are not
    # repeats; encoder counts repeat at rest and are not checked.
    fix = GnssFix(0.1, 34.3, 108.07, 450.0, FixQuality.RTK_FIXED, 20, np.full(3, 0.01))
    none = GnssFix(0.2, np.nan, np.nan, np.nan, FixQuality.NONE, 0, np.full(3, np.nan))
    assert not frozen.is_repeat(fix)
    assert frozen.is_repeat(dataclasses.replace(fix, stamp_s=0.2))
    assert not frozen.is_repeat(none) and not frozen.is_repeat(
        dataclasses.replace(none, stamp_s=0.3)
    )
    rest = _wheels(0.0, [0.0] * 4)
    assert not frozen.is_repeat(rest) and not frozen.is_repeat(dataclasses.replace(rest, stamp_s=1))
    assert frozen.repeats == 3


def test_the_forward_speed_is_refused_when_the_counts_cannot_be_right() -> None:
    before = _wheels(0.0, [0.0] * 4)
    assert abs(forward_speed_mps(_wheels(0.02, [0.02] * 4), before, 1.5) - 1.0) < 0.01
    # A skid turn: the sides differ, each side's wheels agree.
    turn = forward_speed_mps(_wheels(0.02, [0.01, 0.03, 0.01, 0.03]), before, 1.5)
    assert abs(turn - 1.0) < 0.01
    # One encoder not counting at 1 m/s: refused; at a crawl the disagreement is noise.
    assert forward_speed_mps(_wheels(0.02, [0.02, 0.02, 0.0, 0.02]), before, 1.5) is None
    assert forward_speed_mps(_wheels(0.02, [0.001, 0.001, 0.0, 0.001]), before, 1.5) is not None
    # A jump (a frozen stream catching up: 4 s of counts in one message): refused.
    assert forward_speed_mps(_wheels(0.02, [4.0] * 4), before, 1.5) is None
    assert forward_speed_mps(_wheels(0.0, [0.0] * 4), before, 1.5) is None  # no time
