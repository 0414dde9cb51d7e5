"""The clock and the sensor scheduler: rates, latencies, stamp order, no future."""

from __future__ import annotations

import numpy as np
import pytest

from orchard_sim.sim.clock import SimClock
from orchard_sim.sim.scheduler import Later, Scheduler, settled


def test_control_period_must_divide_into_physics_steps() -> None:
    clock = SimClock(0.002, 50.0)
    assert clock.steps_per_control == 10
    assert clock.control_period_s == pytest.approx(0.02)
    with pytest.raises(ValueError, match="whole number"):
        SimClock(0.002, 30.0)
    with pytest.raises(ValueError, match="whole number"):
        SimClock(0.002, 1000.0)


def test_clock_time_is_derived_from_the_step_count() -> None:
    clock = SimClock(0.002, 50.0)
    for _ in range(100_000):
        clock.advance()
    assert clock.time_s == 200.0
    clock.reset()
    assert clock.time_s == 0.0


def run(scheduler: Scheduler, steps: int) -> list:
    out = []
    for step in range(1, steps + 1):
        scheduler.tick(step)
        out += scheduler.ready(step * scheduler.physics_step_s)
    return out


def test_tasks_sample_at_their_rates_and_arrive_after_their_latency() -> None:
    scheduler = Scheduler(0.002)
    scheduler.add("imu", 100.0, lambda t: ("imu", t))
    scheduler.add("lidar", 10.0, lambda t: ("lidar", t), latency_s=0.03)
    deliveries = run(scheduler, 500)  # one second
    imu = [d for d in deliveries if d.name == "imu"]
    lidar = [d for d in deliveries if d.name == "lidar"]
    assert len(imu) == 100
    # Sampled at 0.1 .. 1.0 s; the 1.0 s scan arrives at 1.03 s, after the end.
    assert len(lidar) == 9
    assert [round(d.stamp_s, 6) for d in lidar[:2]] == [0.1, 0.2]
    for d in deliveries:
        assert d.delivered_s == pytest.approx(d.stamp_s + (0.03 if d.name == "lidar" else 0.0))
        assert d.reading == (d.name, d.stamp_s)


def test_deliveries_come_in_order_and_never_early() -> None:
    scheduler = Scheduler(0.001)
    scheduler.add("slow", 20.0, lambda t: t, latency_s=0.045)
    scheduler.add("fast", 200.0, lambda t: t, latency_s=0.002)
    released_at = []
    for step in range(1, 1001):
        scheduler.tick(step)
        now = step * 0.001
        for d in scheduler.ready(now):
            assert d.delivered_s <= now + 1e-12
            released_at.append(d.delivered_s)
    assert released_at == sorted(released_at)


def test_a_rate_that_does_not_divide_the_step_keeps_exact_stamps() -> None:
    scheduler = Scheduler(0.002)
    called_at: list[float] = []

    def sample(t: float) -> float:
        called_at.append(current[0])
        return t

    current = [0.0]
    scheduler.add("imu", 200.0, sample)
    stamps = []
    for step in range(1, 501):
        current[0] = step * 0.002
        scheduler.tick(step)
        stamps += [d.stamp_s for d in scheduler.ready(current[0])]
    assert len(stamps) == 200  # 5 ms .. 1 s
    np.testing.assert_allclose(stamps, 0.005 * np.arange(1, 201), atol=1e-12)
    # Sampled at the first physics step at or after each ideal time, never before it.
    lag = np.array(called_at) - np.array(stamps)
    assert lag.min() >= -1e-12 and lag.max() <= 0.002 + 1e-12


def test_bad_tasks_are_refused() -> None:
    scheduler = Scheduler(0.002)
    scheduler.add("a", 10.0, lambda t: t)
    with pytest.raises(ValueError, match="already"):
        scheduler.add("a", 10.0, lambda t: t)
    with pytest.raises(ValueError, match="faster than the physics rate"):
        scheduler.add("b", 600.0, lambda t: t)
    with pytest.raises(ValueError, match="latency"):
        scheduler.add("c", 10.0, lambda t: t, latency_s=-0.1)


def test_a_reading_made_later_is_begun_first_and_waited_for_when_read() -> None:
    # The camera's way: ``begin`` at the start of the step it is due in, before the tasks
    # registered ahead of it sample; a Later out of ``sample``, resolved when the delivery's
    # reading is read, in the same order as readings made in line.
    events: list[str] = []
    scheduler = Scheduler(0.002)
    scheduler.add("lidar", 10.0, lambda t: events.append(f"lidar {t:.1f}") or "scan")

    def later(t: float) -> Later:
        events.append(f"sample {t:.1f}")
        return Later(lambda: events.append(f"made {t:.1f}") or f"frame {t:.1f}")

    scheduler.add("camera", 10.0, later, begin=lambda t: events.append(f"begin {t:.1f}"))
    deliveries = run(scheduler, 100)  # 0.2 s
    in_step = ["begin", "lidar", "sample"]
    assert events == [f"{e} 0.1" for e in in_step] + [f"{e} 0.2" for e in in_step]
    assert [d.name for d in deliveries] == ["lidar", "camera", "lidar", "camera"]
    assert deliveries[1].reading == "frame 0.1"
    assert deliveries[1].reading == "frame 0.1"  # made once
    assert events[-1] == "made 0.1"
    assert settled(deliveries[3].made) == "frame 0.2" and deliveries[2].reading == "scan"
    assert events.count("made 0.1") == 1
