"""The closed loop: the nav stack drives the robot from sensor messages alone.

Everything a run needs is built before the loop starts (the orchard, the simulation, the nav
stack with its maps); the loop hands messages to the localizer, plans once the robot knows
where it is, and turns estimates into twists. :mod:`orchard_sim.harness.run` puts a prior map
in front of it and writes the results.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nav_stack.planning.path import PlannedPath
from orchard_sim.config import Scenario, ScenarioError
from orchard_sim.harness.nav_setup import NavStack, build_nav_stack, ground_truth_message
from orchard_sim.harness.session import Session, start_pose
from orchard_sim.robot.drive import Twist
from orchard_sim.scoring.integrity import integrity_metrics
from orchard_sim.scoring.metrics import Metric, run_metrics, sensor_metrics
from orchard_sim.scoring.navigation import EstimateTrack, navigation_metrics
from orchard_sim.scoring.obstacles import obstacle_metrics
from orchard_sim.seeding import orchard_change_rng, survey_rng, world_rng
from orchard_sim.sensors.suite import SensorLog
from orchard_sim.sim.scheduler import Delivery
from orchard_sim.sim.truth import GroundTruth
from orchard_sim.viz.recorder import NullRecorder
from orchard_sim.world import make_layout
from orchard_sim.world.changes import changed_layout
from orchard_sim.world.layout import OrchardLayout


@dataclass(frozen=True)
class RunResult:
    """What a run produced."""

    metrics: dict[str, Metric]
    truth: GroundTruth
    warnings: tuple[str, ...]
    sensor_log: SensorLog
    estimate: EstimateTrack
    path: PlannedPath | None
    nav: NavStack
    layout: OrchardLayout
    notes: tuple[str, ...] = ()
    """What the harness did for the run that its user should hear (e.g. a map built)."""


wall_clock = time.perf_counter
"""The clock nav work is timed by (a test may replace it)."""

local_planner_clock = time.perf_counter
"""The clock of the local planner's own timing metric (its time is nav work: ``wall_clock``
times it as part of planning and control)."""


class CommandQueue:
    """Commands in flight from the nav stack to the drive, each due at its ready time.

    :meth:`due` gives the newest command whose ready time has come (older ones it overtakes
    are dropped, as a drive keeps only its latest set-point) and holds the last one until then.
    """

    def __init__(self) -> None:
        self._pending: list[tuple[float, Twist]] = []
        self._acting = Twist(0.0, 0.0)

    def push(self, ready_s: float, twist: Twist) -> None:
        """A command computed now, acting from ``ready_s`` (simulated time)."""
        self._pending.append((ready_s, twist))

    def due(self, now_s: float) -> Twist:
        """The command acting at ``now_s``."""
        ready = [k for k, (ready_s, _) in enumerate(self._pending) if ready_s <= now_s]
        if ready:
            self._acting = self._pending[ready[-1]][1]
            del self._pending[: ready[-1] + 1]
        return self._acting


def drive_closed_loop(
    scenario: Scenario,
    prior_map_path: str | None = None,
    recorder: NullRecorder | None = None,
    observers: Sequence[Callable[[NavStack], Any]] = (),
    keep_lidar_points: bool = True,
) -> RunResult:
    """Run a scenario in memory: the nav stack drives the robot from sensor messages alone.

    Each control period the localizer is handed every message that has arrived (in arrival
    order, :mod:`nav_stack.interfaces`; each call timed), then asked for its estimate; once
    it has one that is not ``lost``, the planner plans the mission from it; the controller
    turns estimate and path into the twist for the next period. The run ends when the
    controller has finished the path or at ``sim.max_duration_s``.

    Args:
        scenario: The scenario.
        prior_map_path: The prior map for a localizer that needs one (see
            :func:`orchard_sim.harness.prior_map.prior_map_for`).
        recorder: Where to record the run for viewing (e.g. a
            :class:`~orchard_sim.viz.recorder.RerunRecorder`); nothing is recorded by default.
        observers: Factories, called with the nav stack once it is built, of objects with
            ``update(message)`` that are handed every sensor message the localizer gets
            (e.g. a mapper riding along).
        keep_lidar_points: Keep every LiDAR scan's returns in the result's sensor log
            (``run`` does not: nothing it writes needs them, and they grow by 0.5 GB a
            simulated minute).

    Raises:
        ScenarioError: If the route, the nav components or the vector map are refused.
    """
    recorder = recorder or NullRecorder()
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))
    changes = scenario.realism.active("orchard_changes")
    if changes is not None:  # the orchard now, not as its prior map shows it
        layout = changed_layout(layout, changes, orchard_change_rng(scenario.seed))
    start = start_pose(layout, scenario)
    session = Session(scenario, layout, start, keep_lidar_points)
    try:
        nav = build_nav_stack(
            scenario, session.sim.model, layout, survey_rng(scenario.seed), prior_map_path
        )
        riders = [make(nav) for make in observers]
    except BaseException:
        session.close()
        raise
    sim, localizer, controller = session.sim, nav.localizer, nav.controller
    local = nav.local_planner
    layout = session.layout  # with today's static obstacles
    recorder.start(layout, nav.vector_map, nav.context.geodetic_origin)
    recorder.robot(nav.context, session.suite.mounts())
    log = session.suite.log
    feed_truth = bool(getattr(localizer, "uses_ground_truth", False))
    path: PlannedPath | None = None
    update_s: list[float] = []
    local_s: list[float] = []
    followed: PlannedPath | None = None  # the local planner's path the controller follows
    plan_states: list[str] = []
    held: list[bool] = []  # the controller stood still for a lost or too uncertain estimate
    est_rows: list[tuple[float, np.ndarray, np.ndarray, str, np.ndarray]] = []
    modes: list[str] = []
    deliveries: list[Delivery] = []
    measured_delay = scenario.sim.compute_delay == "measured"
    commands = CommandQueue()
    wall_start = wall_clock()
    try:
        while sim.clock.time_s < scenario.sim.max_duration_s:
            nav_s = 0.0  # the nav stack's wall time this period (not the simulator's)
            for delivery in deliveries:
                tic = wall_clock()
                localizer.update(delivery.reading)
                update_s.append(wall_clock() - tic)
                nav_s += update_s[-1]
                for rider in riders:
                    rider.update(delivery.reading)
                if path is not None:
                    local.sense(delivery.reading)
                recorder.reading(
                    sim.clock.time_s, delivery.name, delivery.reading, log.truth[delivery.name][-1]
                )
            deliveries = []  # handed over
            if feed_truth:
                localizer.update(ground_truth_message(sim.state))
            tic = wall_clock()
            estimate = localizer.estimate()
            nav_s += wall_clock() - tic
            modes.append(localizer.mode)
            recorder.poses(sim.clock.time_s, sim.state, estimate)
            if estimate is not None:
                est_rows.append(
                    (
                        estimate.stamp_s,
                        estimate.position_m,
                        estimate.quat_wxyz,
                        estimate.mode,
                        estimate.covariance,
                    )
                )
            tic = wall_clock()
            if path is None and estimate is not None and estimate.mode != "lost":
                xy = estimate.position_m[:2]
                try:
                    path = nav.planner.plan(
                        nav.vector_map, (float(xy[0]), float(xy[1]), estimate.yaw_rad), nav.mission
                    )
                except ValueError as error:
                    raise ScenarioError(
                        f"nav.planner = {scenario.nav.planner!r}: {error}"
                    ) from None
                local.reset(path, nav.vector_map)
                recorder.planned(sim.clock.time_s, path)
            limit = float("inf")
            if path is not None:
                tic_local = local_planner_clock()
                local_plan = local.plan(estimate, sim.clock.time_s)
                local_s.append(local_planner_clock() - tic_local)
                limit = local_plan.speed_limit_mps
                plan_states.append(local_plan.state)
                if local_plan.path is not followed:
                    followed = local_plan.path
                    controller.reset(followed)
            if path is not None and controller.finished:
                break
            command = controller.command(estimate, sim.clock.time_s) if path is not None else None
            if path is not None:
                held.append(bool(getattr(controller, "holding", False)))
            twist = Twist(command.linear_mps, command.angular_radps) if command else Twist(0.0, 0.0)
            if limit <= 0.0:  # wait: no creeping, no turning on the spot
                twist = Twist(0.0, 0.0)
            elif abs(twist.linear_mps) > limit:  # slow down on the same curve
                scale = limit / abs(twist.linear_mps)
                twist = Twist(twist.linear_mps * scale, twist.angular_radps * scale)
            if measured_delay:
                nav_s += wall_clock() - tic
                commands.push(sim.clock.time_s + scenario.sim.compute_time_scale * nav_s, twist)
                twist = commands.due(sim.clock.time_s)
            recorder.command(sim.clock.time_s, twist.linear_mps, twist.angular_radps)
            deliveries = session.step(twist)
        for delivery in deliveries:  # made in the last period, never handed over: recorded
            recorder.reading(
                sim.clock.time_s, delivery.name, delivery.reading, log.truth[delivery.name][-1]
            )
    finally:
        session.close()
    wall = wall_clock() - wall_start

    truth = sim.truth()
    track = EstimateTrack(
        np.array([r[0] for r in est_rows]),
        np.array([r[1] for r in est_rows]).reshape(-1, 3),
        np.array([r[2] for r in est_rows]).reshape(-1, 4),
        np.array([r[3] for r in est_rows], dtype=object),
        np.array([r[4] for r in est_rows], dtype=float).reshape(-1, 6, 6),
    )
    finished = path is not None and controller.finished
    metrics = run_metrics(
        truth, sim.collisions, wall, path.length_m if path is not None else 0.0, finished
    )
    metrics.update(
        obstacle_metrics(
            truth, sim.collisions_by_kind, layout, session.course, np.array(local_s), plan_states
        )
    )
    metrics.update(sensor_metrics(session.suite.log))
    metrics.update(
        navigation_metrics(truth, track, path, layout, np.array(modes), np.array(update_s))
    )
    metrics.update(integrity_metrics(truth, track, scenario.faults))
    metrics["control_hold_fraction"] = Metric(
        float(np.mean(held)) if held else 0.0,
        "fraction",
        "control periods the controller stood still: estimate lost or too uncertain",
    )
    recorder.metrics(sim.clock.time_s, metrics)
    recorder.close()
    return RunResult(
        metrics,
        truth,
        tuple(sim.warnings()),
        session.suite.log,
        track,
        path,
        nav,
        layout,
    )
