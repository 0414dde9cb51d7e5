"""Conformance checks: does a component honour its contract in :mod:`nav_stack.interfaces`?

Run by the test suite over every registered component, and usable by a third-party package
on its own::

    from nav_stack.conformance import check_localizer
    check_localizer(lambda: MyLocalizer(context), recorded_messages)

Each check raises :class:`ConformanceError` naming the first broken rule.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from nav_stack.messages import GroundTruthPose, LocalPlan, PoseEstimate, TwistCommand
from nav_stack.planning.path import PlannedPath


class ConformanceError(AssertionError):
    """A component breaks its contract."""


def _fingerprint(estimate: PoseEstimate | None) -> tuple[Any, ...] | None:
    if estimate is None:
        return None
    return (
        estimate.stamp_s,
        tuple(np.round(estimate.position_m, 12)),
        tuple(np.round(estimate.quat_wxyz, 12)),
        estimate.mode,
    )


def _run_localizer(localizer: Any, messages: Sequence[Any]) -> list[tuple[Any, ...] | None]:
    out = []
    latest = -np.inf
    for message in messages:
        localizer.update(message)
        latest = max(latest, message.stamp_s)
        estimate = localizer.estimate()
        if not isinstance(localizer.mode, str):
            raise ConformanceError(f"{localizer.name}: mode is {localizer.mode!r}, not a str")
        if estimate is not None:
            if estimate.stamp_s > latest + 1e-9:
                raise ConformanceError(
                    f"{localizer.name}: estimate stamped {estimate.stamp_s:.6f} s after the "
                    f"newest message ({latest:.6f} s): it reads the future"
                )
            values = np.concatenate([estimate.position_m, estimate.quat_wxyz])
            if not np.all(np.isfinite(values)):
                raise ConformanceError(f"{localizer.name}: non-finite estimate {values}")
        out.append(_fingerprint(estimate))
    return out


def check_localizer(make: Callable[[], Any], messages: Sequence[Any], seed: int = 0) -> None:
    """Check a localizer on a recorded stream of messages in arrival order.

    Rules: it never answers an estimate newer than the newest message; a reset returns it to
    its state after construction; two instances give identical estimates; reordered and
    missing messages do not make it crash or give non-finite estimates.

    Args:
        make: Builds a fresh localizer.
        messages: Sensor messages (and :class:`GroundTruthPose` for localizers that use it)
            in the order the simulator delivers them (arrival order: a LiDAR sweep after the
            IMU samples of its sweep, see :mod:`nav_stack.interfaces`), including stretches
            with and without motion.
        seed: Seed for the reordering and dropping.

    Raises:
        ConformanceError: The first rule broken.
    """
    localizer = make()
    if not localizer.uses_ground_truth:
        messages = [m for m in messages if not isinstance(m, GroundTruthPose)]
    first = _run_localizer(localizer, messages)
    if all(f is None for f in first):
        raise ConformanceError(f"{localizer.name}: never gave an estimate on the stream")
    localizer.reset()
    if localizer.estimate() is not None:
        raise ConformanceError(f"{localizer.name}: still has an estimate after reset()")
    if _run_localizer(localizer, messages) != first:
        raise ConformanceError(f"{localizer.name}: a reset run differs from the first run")
    if _run_localizer(make(), messages) != first:
        raise ConformanceError(f"{localizer.name}: two instances differ (not deterministic)")
    rng = np.random.default_rng(seed)
    shuffled = list(messages)
    for i in rng.choice(len(shuffled) - 1, size=max(1, len(shuffled) // 20), replace=False):
        shuffled[i], shuffled[i + 1] = shuffled[i + 1], shuffled[i]
    _run_localizer(make(), shuffled)
    kept = [m for m in messages if rng.random() > 0.2]
    _run_localizer(make(), kept)


def check_controller(
    make: Callable[[], Any], path: PlannedPath, estimates: Sequence[PoseEstimate]
) -> None:
    """Check a controller along a path with a sequence of estimates.

    Rules: commands respect the speed and yaw-rate limits of its context; no estimate or a
    ``lost`` one gives a stop; a reset returns it to its state after construction; two
    instances give identical commands; a far-off or non-finite estimate does not crash it.

    Raises:
        ConformanceError: The first rule broken.
    """

    def run(controller: Any) -> list[tuple[float, float]]:
        controller.reset(path)
        out = []
        for estimate in estimates:
            cmd = controller.command(estimate, estimate.stamp_s)
            if not isinstance(cmd, TwistCommand):
                raise ConformanceError(f"{controller.name}: command() returned {cmd!r}")
            ctx = controller.context
            if abs(cmd.linear_mps) > ctx.max_speed_mps + 1e-9:
                raise ConformanceError(
                    f"{controller.name}: linear {cmd.linear_mps} m/s over the limit "
                    f"{ctx.max_speed_mps}"
                )
            if abs(cmd.angular_radps) > ctx.max_angular_rate_radps + 1e-9:
                raise ConformanceError(
                    f"{controller.name}: angular {cmd.angular_radps} rad/s over the limit "
                    f"{ctx.max_angular_rate_radps}"
                )
            out.append((cmd.linear_mps, cmd.angular_radps))
        return out

    controller = make()
    first = run(controller)
    if run(controller) != first:
        raise ConformanceError(f"{controller.name}: a reset run differs from the first run")
    if run(make()) != first:
        raise ConformanceError(f"{controller.name}: two instances differ (not deterministic)")
    probe = make()
    probe.reset(path)
    stop = probe.command(None, 0.0)
    if (stop.linear_mps, stop.angular_radps) != (0.0, 0.0):
        raise ConformanceError(f"{probe.name}: no estimate, yet it commands {stop}")
    sample = estimates[len(estimates) // 2]
    lost = PoseEstimate(
        sample.stamp_s, sample.position_m, sample.quat_wxyz, sample.covariance, "lost"
    )
    cmd = probe.command(lost, sample.stamp_s)
    if (cmd.linear_mps, cmd.angular_radps) != (0.0, 0.0):
        raise ConformanceError(f"{probe.name}: the localizer is lost, yet it commands {cmd}")
    for position in (sample.position_m + np.array([10.0, -10.0, 0.0]), np.full(3, np.nan)):
        odd = PoseEstimate(sample.stamp_s, position, sample.quat_wxyz, sample.covariance, "rtk")
        cmd = probe.command(odd, sample.stamp_s)
        if not np.isfinite([cmd.linear_mps, cmd.angular_radps]).all():
            raise ConformanceError(f"{probe.name}: non-finite command {cmd} for {position}")


def check_local_planner(
    make: Callable[[], Any],
    path: PlannedPath,
    vector_map: Any,
    steps: Sequence[tuple[Sequence[Any], PoseEstimate]],
) -> None:
    """Check a local planner along a path with per-period messages and estimates.

    Rules: every answer is a :class:`LocalPlan` with a path and a speed limit >= 0; a reset
    returns it to its state after construction; two instances answer the same; no estimate, a
    ``lost`` one or a non-finite one does not crash it.

    Raises:
        ConformanceError: The first rule broken.
    """

    def run(planner: Any) -> list[tuple[float, str, int]]:
        planner.reset(path, vector_map)
        out = []
        for messages, estimate in steps:
            for message in messages:
                planner.sense(message)
            plan = planner.plan(estimate, estimate.stamp_s)
            if not isinstance(plan, LocalPlan) or not isinstance(plan.path, PlannedPath):
                raise ConformanceError(f"{planner.name}: plan() returned {plan!r}")
            if not plan.speed_limit_mps >= 0.0:
                raise ConformanceError(
                    f"{planner.name}: speed limit {plan.speed_limit_mps} (must be >= 0)"
                )
            out.append((plan.speed_limit_mps, plan.state, len(plan.path.points_xy_m)))
        return out

    planner = make()
    first = run(planner)
    if run(planner) != first:
        raise ConformanceError(f"{planner.name}: a reset run differs from the first run")
    if run(make()) != first:
        raise ConformanceError(f"{planner.name}: two instances differ (not deterministic)")
    probe = make()
    probe.reset(path, vector_map)
    sample = steps[len(steps) // 2][1]
    lost = PoseEstimate(
        sample.stamp_s, sample.position_m, sample.quat_wxyz, sample.covariance, "lost"
    )
    odd = PoseEstimate(
        sample.stamp_s, np.full(3, np.nan), sample.quat_wxyz, sample.covariance, "rtk"
    )
    for estimate in (None, lost, odd):
        plan = probe.plan(estimate, sample.stamp_s)
        if not isinstance(plan, LocalPlan) or not plan.speed_limit_mps >= 0.0:
            raise ConformanceError(f"{probe.name}: plan({estimate!r}) returned {plan!r}")
