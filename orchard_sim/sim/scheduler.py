"""When sensors sample and when their readings arrive.

Following dm_control's observables, *when* a sensor samples (its rate) and *when* the reading
reaches the consumer (its latency) are kept apart from *what* it measures. The scheduler owns
both: at each physics step it asks every due task to sample, stamps the reading with the
sampling time, and holds it until ``stamp + latency``. Readings are released in delivery
order (ties by stamp, then by registration order), so a consumer never sees the future.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from orchard_sim.sim.clock import steps_per_period


@dataclass(frozen=True)
class Delivery:
    """A reading released by the scheduler."""

    name: str
    stamp_s: float
    delivered_s: float
    reading: Any


@dataclass(order=True)
class _Pending:
    delivered_s: float
    stamp_s: float
    seq: int
    name: str = field(compare=False)
    reading: Any = field(compare=False)


@dataclass
class _Task:
    name: str
    period_steps: int
    latency_s: float
    sample: Callable[[float], Any]
    phase_steps: int


class Scheduler:
    """Periodic sampling tasks on a physics-step grid.

    Args:
        physics_step_s: The physics timestep; every task period must be a whole number of it.
    """

    def __init__(self, physics_step_s: float) -> None:
        self.physics_step_s = physics_step_s
        self._tasks: list[_Task] = []
        self._pending: list[_Pending] = []
        self._seq = itertools.count()

    def add(
        self,
        name: str,
        rate_hz: float,
        sample: Callable[[float], Any],
        latency_s: float = 0.0,
        phase_s: float = 0.0,
    ) -> None:
        """Register a task that samples at ``rate_hz`` and is delivered ``latency_s`` later.

        Args:
            name: Task name (unique).
            rate_hz: Sampling rate.
            sample: Called with the sampling time; returns the reading (None: no reading).
            latency_s: Delay from sampling to delivery (>= 0).
            phase_s: Offset of the first sample from t = 0.

        Raises:
            ValueError: On a duplicate name, a period that is not a whole number of physics
                steps, or a negative latency.
        """
        if any(task.name == name for task in self._tasks):
            raise ValueError(f"a task named {name!r} is already scheduled")
        try:
            period_steps = steps_per_period(rate_hz, self.physics_step_s)
        except ValueError as error:
            raise ValueError(f"{name}: {error}") from None
        if latency_s < 0.0:
            raise ValueError(f"{name}: latency must be >= 0, got {latency_s}")
        phase = round(phase_s / self.physics_step_s)
        self._tasks.append(_Task(name, period_steps, latency_s, sample, phase))

    def tick(self, physics_step: int) -> None:
        """Sample every task due at this physics step and queue its reading."""
        t = physics_step * self.physics_step_s
        for task in self._tasks:
            if physics_step >= task.phase_steps and (
                (physics_step - task.phase_steps) % task.period_steps == 0
            ):
                reading = task.sample(t)
                if reading is not None:
                    heapq.heappush(
                        self._pending,
                        _Pending(t + task.latency_s, t, next(self._seq), task.name, reading),
                    )

    def ready(self, time_s: float) -> list[Delivery]:
        """Release every reading whose delivery time has come, in delivery order."""
        out = []
        while self._pending and self._pending[0].delivered_s <= time_s + 1e-12:
            p = heapq.heappop(self._pending)
            out.append(Delivery(p.name, p.stamp_s, p.delivered_s, p.reading))
        return out

    def reset(self) -> None:
        """Drop every queued reading (tasks stay registered)."""
        self._pending.clear()
        self._seq = itertools.count()
