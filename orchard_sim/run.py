"""One run of a scenario: build the orchard, drive the route, score it, write the results.

The results folder holds ``config.yaml`` (the resolved scenario), ``truth.tum`` (ground truth,
TUM format), ``truth.npz`` (every truth field), ``estimate.tum``, ``path.csv``, the
``vector_map/`` the robot was given, ``orchard.csv`` (the true layout as a survey table, for
plots), ``metrics.json`` and the sensor logs. It is written under a
temporary name and renamed into place at the end, so a folder that exists is complete, and an
earlier run's folder is replaced only once the new one is whole.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from nav_stack.planning.path import Path
from orchard_sim.config import Scenario, ScenarioError, scenario_to_yaml
from orchard_sim.navigation import NavStack, build_nav_stack, ground_truth_message
from orchard_sim.robot.drive import SkidSteerDrive, Twist
from orchard_sim.scoring.metrics import Metric, run_metrics, sensor_metrics, write_metrics
from orchard_sim.scoring.navigation import EstimateTrack, navigation_metrics
from orchard_sim.seeding import child_generators
from orchard_sim.sensors.suite import SensorLog, SensorSuite
from orchard_sim.sim.clock import SimClock
from orchard_sim.sim.loop import Simulation
from orchard_sim.sim.scheduler import Delivery, Scheduler
from orchard_sim.sim.truth import GroundTruth, write_tum
from orchard_sim.viz.recorder import NullRecorder
from orchard_sim.world import make_layout
from orchard_sim.world.build import build_model
from orchard_sim.world.layout import OrchardLayout
from orchard_sim.world.survey import export_survey


@dataclass(frozen=True)
class RunResult:
    """What a run produced."""

    metrics: dict[str, Metric]
    truth: GroundTruth
    warnings: tuple[str, ...]
    sensor_log: SensorLog
    estimate: EstimateTrack
    path: Path | None
    nav: NavStack
    layout: OrchardLayout
    notes: tuple[str, ...] = ()


class Session:
    """The simulation and the sensors of a scenario, wired together and reset.

    Args:
        scenario: The scenario.
        layout: Its orchard.
        start_xy_yaw: Where the robot starts (world x, y in metres, yaw in radians).
    """

    def __init__(
        self, scenario: Scenario, layout: OrchardLayout, start_xy_yaw: tuple[float, float, float]
    ) -> None:
        camera = scenario.sensors.camera
        model = build_model(
            layout,
            scenario.robot,
            start_xy_yaw,
            scenario.sim.physics_step_s,
            camera.render_profile,
            (camera.width_px, camera.height_px),
        )
        clock = SimClock(scenario.sim.physics_step_s, scenario.sim.control_rate_hz)
        self.scheduler = Scheduler(clock.physics_step_s)
        self.sim = Simulation(
            model,
            clock,
            SkidSteerDrive(scenario.robot, clock.control_period_s),
            layout.terrain,
            self.scheduler,
        )
        self.suite = SensorSuite(scenario, model, self.sim.data, layout)
        self.suite.attach(self.scheduler)
        self.sim.on_physics_step = self.suite.context.record
        self.start_xy_yaw = start_xy_yaw
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0 at the start pose, the sensors powered on with ``seed``'s noise."""
        self.sim.reset(self.start_xy_yaw)
        self.suite.reset(seed)

    def step(self, command: Twist) -> list[Delivery]:
        """One control period; readings that arrived are kept in the sensor log and returned."""
        self.sim.step(command)
        deliveries = self.scheduler.ready(self.sim.clock.time_s)
        for delivery in deliveries:
            self.suite.record(delivery.name, delivery.reading)
        return deliveries

    def close(self) -> None:
        """Release the sensors' resources (the camera's renderer)."""
        self.suite.close()


def start_pose(layout: OrchardLayout, scenario: Scenario) -> tuple[float, float, float]:
    """Where the robot stands at t = 0: the start of the mission's first alley (true lane).

    Raises:
        ScenarioError: If the route names an alley the orchard does not have.
    """
    for alley in scenario.route.alleys:
        if alley >= len(layout.lanes):
            raise ScenarioError(
                f"route.alleys = {list(scenario.route.alleys)}: alley {alley} does not exist "
                f"(the orchard has alleys 0..{len(layout.lanes) - 1})"
            )
    lane = layout.lanes[scenario.route.alleys[0]]
    x, y = lane.points_xy_m[0]
    return float(x), float(y), float(lane.heading_rad[0])


def simulate(
    scenario: Scenario,
    recorder: NullRecorder | None = None,
    observers: Sequence[Callable[[NavStack], Any]] = (),
) -> RunResult:
    """Run a scenario in memory: the nav stack drives the robot from sensor messages alone.

    Each control period the localizer is handed every message that has arrived (in stamp
    order; each call timed), then asked for its estimate; once it has one that is not
    ``lost``, the planner plans the mission from it; the controller turns estimate and path
    into the twist for the next period. The run ends when the controller has finished the
    path or at ``sim.max_duration_s``.

    Args:
        scenario: The scenario.
        recorder: Where to record the run for viewing (e.g. a
            :class:`~orchard_sim.viz.recorder.RerunRecorder`); nothing is recorded by default.
        observers: Factories, called with the nav stack once it is built, of objects with
            ``update(message)`` that are handed every sensor message the localizer gets
            (e.g. a mapper riding along).

    Raises:
        ScenarioError: If the route, the nav components or the vector map are refused.
    """
    recorder = recorder or NullRecorder()
    streams = child_generators(scenario.seed)
    layout = make_layout(scenario.orchard, streams["world"])
    start = start_pose(layout, scenario)
    notes: list[str] = []
    session = Session(scenario, layout, start)
    try:
        nav = build_nav_stack(scenario, session.sim.model, layout, streams["map_survey"])
        for note in nav.notes:
            notes.append(note)
        riders = [make(nav) for make in observers]
    except BaseException:
        session.close()
        raise
    sim, localizer, controller = session.sim, nav.localizer, nav.controller
    recorder.start(layout, nav.vector_map, nav.context.geodetic_origin)
    log = session.suite.log
    feed_truth = bool(getattr(localizer, "uses_ground_truth", False))
    path: Path | None = None
    update_s: list[float] = []
    est_rows: list[tuple[float, np.ndarray, np.ndarray, str]] = []
    modes: list[str] = []
    deliveries: list[Delivery] = []
    wall_start = time.perf_counter()
    try:
        while sim.clock.time_s < scenario.sim.max_duration_s:
            for delivery in deliveries:
                tic = time.perf_counter()
                localizer.update(delivery.reading)
                update_s.append(time.perf_counter() - tic)
                for rider in riders:
                    rider.update(delivery.reading)
                recorder.reading(
                    sim.clock.time_s, delivery.name, delivery.reading, log.truth[delivery.name][-1]
                )
            if feed_truth:
                localizer.update(ground_truth_message(sim.state))
            estimate = localizer.estimate()
            modes.append(localizer.mode)
            recorder.poses(sim.clock.time_s, sim.state, estimate)
            if estimate is not None:
                est_rows.append(
                    (estimate.stamp_s, estimate.position_m, estimate.quat_wxyz, estimate.mode)
                )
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
                controller.reset(path)
                recorder.planned(sim.clock.time_s, path)
            if path is not None and controller.finished:
                break
            command = controller.command(estimate, sim.clock.time_s) if path is not None else None
            twist = Twist(command.linear_mps, command.angular_radps) if command else Twist(0.0, 0.0)
            deliveries = session.step(twist)
    finally:
        session.close()
    wall = time.perf_counter() - wall_start

    truth = sim.truth()
    track = EstimateTrack(
        np.array([r[0] for r in est_rows]),
        np.array([r[1] for r in est_rows]).reshape(-1, 3),
        np.array([r[2] for r in est_rows]).reshape(-1, 4),
        np.array([r[3] for r in est_rows], dtype=object),
    )
    finished = path is not None and controller.finished
    metrics = run_metrics(
        truth, sim.collisions, wall, path.length_m if path is not None else 0.0, finished
    )
    metrics.update(sensor_metrics(session.suite.log))
    metrics.update(
        navigation_metrics(truth, track, path, layout, np.array(modes), np.array(update_s))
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
        tuple(notes),
    )


def run_scenario(
    scenario: Scenario, out_dir: str | FilePath, recorder: NullRecorder | None = None
) -> RunResult:
    """Run a scenario and write its results folder (see the module docstring)."""
    out_dir = FilePath(out_dir)
    result = simulate(scenario, recorder)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = FilePath(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        (staging / "config.yaml").write_text(scenario_to_yaml(scenario))
        result.truth.write_tum(staging / "truth.tum")
        result.truth.save_npz(staging / "truth.npz")
        track = result.estimate
        write_tum(staging / "estimate.tum", track.time_s, track.position_m, track.quat_wxyz)
        if result.path is not None:
            write_path_csv(result.path, staging / "path.csv")
        result.nav.vector_map.save(staging / "vector_map")
        export_survey(result.layout, staging / "orchard.csv")
        write_metrics(result.metrics, staging / "metrics.json")
        write_sensor_logs(result.sensor_log, staging)
        _replace_dir(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return result


def write_sensor_logs(log: SensorLog, folder: FilePath) -> None:
    """GNSS fixes as CSV (with their true errors), IMU and encoder samples as NumPy archives.

    LiDAR scans and camera frames are not written: a 90 s run holds 15 million points.
    """
    fixes = log.readings.get("gnss", [])
    if fixes:
        rows = []
        for fix, truth in zip(fixes, log.truth["gnss"], strict=True):
            rows.append(
                [
                    fix.stamp_s,
                    fix.latitude_deg,
                    fix.longitude_deg,
                    fix.height_m,
                    int(fix.quality),
                    fix.satellites_used,
                    *fix.sigma_enu_m,
                    *truth.error_enu_m,
                    truth.view.clear,
                    truth.view.blocked_fraction,
                ]
            )
        header = (
            "stamp_s,latitude_deg,longitude_deg,height_m,quality,satellites_used,"
            "sigma_e_m,sigma_n_m,sigma_u_m,true_error_e_m,true_error_n_m,true_error_u_m,"
            "clear_satellites,blocked_fraction"
        )
        np.savetxt(
            folder / "gnss.csv",
            np.array(rows),
            delimiter=",",
            header=header,
            comments="",
            fmt="%.9g",
        )
    samples = log.readings.get("imu", [])
    if samples:
        np.savez(
            folder / "imu.npz",
            stamp_s=np.array([s.stamp_s for s in samples]),
            specific_force_mps2=np.array([s.specific_force_mps2 for s in samples]),
            angular_velocity_radps=np.array([s.angular_velocity_radps for s in samples]),
            magnetic_field_t=np.array([s.magnetic_field_t for s in samples]),
        )
    ticks = log.readings.get("wheel_odometry", [])
    if ticks:
        np.savez(
            folder / "wheel_odometry.npz",
            stamp_s=np.array([m.stamp_s for m in ticks]),
            ticks=np.array([m.ticks for m in ticks]),
            ticks_per_revolution=ticks[0].ticks_per_revolution,
        )


def write_path_csv(path: Path, out: FilePath) -> None:
    """The planned path: one row per point with heading, curvature, speed and turn flag."""
    np.savetxt(
        out,
        np.column_stack(
            [
                path.arc_length_m,
                path.points_xy_m,
                path.heading_rad,
                path.curvature_per_m,
                path.speed_mps,
                path.in_turn.astype(int),
            ]
        ),
        delimiter=",",
        header="arc_length_m,x_m,y_m,heading_rad,curvature_per_m,speed_mps,in_turn",
        comments="",
        fmt="%.6g",
    )


def _replace_dir(new: FilePath, target: FilePath) -> None:
    """Move ``new`` to ``target``; an existing ``target`` is removed only after the move."""
    if not target.exists():
        new.rename(target)
        return
    old = target.with_name(f".{target.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    target.rename(old)
    new.rename(target)
    shutil.rmtree(old, ignore_errors=True)
