"""When sensors sample and when their readings arrive.

Following dm_control's observables, *when* a sensor samples (its rate) and *when* the reading
reaches the consumer (its latency) are kept apart from *what* it measures. The scheduler owns
both: a task samples at the ideal times ``phase + k / rate``; at the first physics step at or
after an ideal time it is called with that ideal time (a 200 Hz IMU on 2 ms physics steps is
called at steps 3, 5, 8, 10, ... with stamps 5, 10, 15, 20 ms and interpolates its state).
The reading is held until ``stamp + latency`` and readings are released in delivery order
(ties by stamp, then by registration order), so a consumer never sees the future.

A task may make its reading on another thread: it returns a :class:`Later`, which the
:class:`Delivery` resolves when its reading is first read, and it may ``begin`` the work at
the start of the physics step it is due in, before the tasks registered ahead of it sample.
The camera does both, so that it renders while the LiDAR casts and the nav stack registers
the scan it is delivered with; readings and their order are the same as without.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


class Later:
    """A reading still being made (on another thread): :meth:`result` waits for it.

    Args:
        make: Returns the reading (e.g. a ``concurrent.futures.Future``'s ``result``); called
            once, by the first :meth:`result`.
    """

    def __init__(self, make: Callable[[], Any]) -> None:
        self._make: Callable[[], Any] | None = make
        self._reading: Any = None

    def result(self) -> Any:
        """The reading (made, or waited for, on the first call)."""
        if self._make is not None:
            self._reading = self._make()
            self._make = None
        return self._reading

    def then(self, change: Callable[[Any], Any]) -> Later:
        """A :class:`Later` of ``change(reading)``."""
        return Later(lambda: change(self.result()))


def settled(reading: Any) -> Any:
    """``reading``, or what it stands for if it is a :class:`Later`."""
    return reading.result() if isinstance(reading, Later) else reading


@dataclass(frozen=True)
class Delivery:
    """A reading released by the scheduler (``made``: the reading, or a :class:`Later`)."""

    name: str
    stamp_s: float
    delivered_s: float
    made: Any

    @property
    def reading(self) -> Any:
        """The reading (waits for it if it is still being made)."""
        return settled(self.made)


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
    period_s: float
    latency_s: float
    sample: Callable[[float], Any]
    phase_s: float
    begin: Callable[[float], None] | None = None
    count: int = 0

    @property
    def next_due_s(self) -> float:
        # From the count, not by accumulation, so ideal times never drift.
        return self.phase_s + self.count * self.period_s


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
        phase_s: float | None = None,
        begin: Callable[[float], None] | None = None,
    ) -> None:
        """Register a task that samples at ``rate_hz`` and is delivered ``latency_s`` later.

        Args:
            name: Task name (unique).
            rate_hz: Sampling rate; at most one sample per physics step.
            sample: Called with the ideal sampling time; returns the reading (None: none).
            latency_s: Delay from sampling to delivery (>= 0).
            phase_s: Time of the first sample (default: one period after t = 0).
            begin: Called with the ideal sampling time at the start of the physics step the
                task is due in, before any task samples (work started ahead of ``sample``).

        Raises:
            ValueError: On a duplicate name, a rate above the physics rate, or a negative
                latency.
        """
        if any(task.name == name for task in self._tasks):
            raise ValueError(f"a task named {name!r} is already scheduled")
        if rate_hz * self.physics_step_s > 1.0 + 1e-9:
            raise ValueError(
                f"{name}: {rate_hz:g} Hz is faster than the physics rate "
                f"{1.0 / self.physics_step_s:g} Hz"
            )
        if latency_s < 0.0:
            raise ValueError(f"{name}: latency must be >= 0, got {latency_s}")
        period = 1.0 / rate_hz
        self._tasks.append(
            _Task(name, period, latency_s, sample, period if phase_s is None else phase_s, begin)
        )

    def tick(self, physics_step: int) -> None:
        """Sample every task whose ideal time has come by this physics step."""
        t = physics_step * self.physics_step_s
        for task in self._tasks:
            if task.begin is not None and task.next_due_s <= t + 1e-9:
                task.begin(task.next_due_s)
        for task in self._tasks:
            while task.next_due_s <= t + 1e-9:
                stamp = task.next_due_s
                task.count += 1
                reading = task.sample(stamp)
                if reading is not None:
                    heapq.heappush(
                        self._pending,
                        _Pending(
                            stamp + task.latency_s, stamp, next(self._seq), task.name, reading
                        ),
                    )

    def ready(self, time_s: float) -> list[Delivery]:
        """Release every reading whose delivery time has come, in delivery order."""
        out = []
        while self._pending and self._pending[0].delivered_s <= time_s + 1e-12:
            p = heapq.heappop(self._pending)
            out.append(Delivery(p.name, p.stamp_s, p.delivered_s, p.reading))
        return out

    def reset(self) -> None:
        """Drop every queued reading and restart every task's clock (tasks stay registered)."""
        self._pending.clear()
        self._seq = itertools.count()
        for task in self._tasks:
            task.count = 0
