"""One run of a scenario: build the orchard, drive the route, score it, write the results.

The results folder holds ``config.yaml`` (the resolved scenario), ``truth.tum`` (ground truth,
TUM format), ``truth.npz`` (every truth field) and ``metrics.json``. It is written under a
temporary name and renamed into place at the end, so a folder that exists is complete, and an
earlier run's folder is replaced only once the new one is whole.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from orchard_sim.config import Scenario, ScenarioError, scenario_to_yaml
from orchard_sim.robot.drive import SkidSteerDrive, Twist
from orchard_sim.scoring.metrics import Metric, run_metrics, sensor_metrics, write_metrics
from orchard_sim.seeding import child_generators
from orchard_sim.sensors.suite import SensorLog, SensorSuite
from orchard_sim.sim.clock import SimClock
from orchard_sim.sim.loop import Simulation
from orchard_sim.sim.route import ScriptedDriver, build_route
from orchard_sim.sim.scheduler import Scheduler
from orchard_sim.sim.truth import GroundTruth
from orchard_sim.world import make_layout
from orchard_sim.world.build import build_model
from orchard_sim.world.layout import OrchardLayout


@dataclass(frozen=True)
class RunResult:
    """What a run produced."""

    metrics: dict[str, Metric]
    truth: GroundTruth
    warnings: tuple[str, ...]
    sensor_log: SensorLog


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
        self.sim.reset(start_xy_yaw)
        self.suite.reset()

    def step(self, command: Twist) -> None:
        """One control period; readings that arrive are kept in the sensor log."""
        self.sim.step(command)
        for delivery in self.scheduler.ready(self.sim.clock.time_s):
            self.suite.record(delivery.name, delivery.reading)

    def close(self) -> None:
        """Release the sensors' resources (the camera's renderer)."""
        self.suite.close()


def simulate(scenario: Scenario) -> RunResult:
    """Run a scenario in memory.

    Raises:
        ScenarioError: If the route names an alley the orchard does not have.
    """
    streams = child_generators(scenario.seed)
    layout = make_layout(scenario.orchard, streams["world"])
    for alley in scenario.route.alleys:
        if alley >= len(layout.lanes):
            raise ScenarioError(
                f"route.alleys = {list(scenario.route.alleys)}: alley {alley} does not exist "
                f"(the orchard has alleys 0..{len(layout.lanes) - 1})"
            )
    route = build_route(layout, scenario.route)
    session = Session(scenario, layout, route.start_xy_yaw)
    driver = ScriptedDriver(route, scenario.robot, scenario.route.lookahead_m)
    sim = session.sim

    wall_start = time.perf_counter()
    try:
        while not driver.finished and sim.clock.time_s < scenario.sim.max_duration_s:
            state = sim.state
            session.step(driver.command(state.position_m[:2], state.yaw_rad))
    finally:
        session.close()
    wall = time.perf_counter() - wall_start

    truth = sim.truth()
    metrics = run_metrics(truth, sim.collisions, wall, route.length_m, driver.finished)
    metrics.update(sensor_metrics(session.suite.log))
    return RunResult(metrics, truth, tuple(sim.warnings()), session.suite.log)


def run_scenario(scenario: Scenario, out_dir: str | Path) -> RunResult:
    """Run a scenario and write its results folder (see the module docstring)."""
    out_dir = Path(out_dir)
    result = simulate(scenario)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        (staging / "config.yaml").write_text(scenario_to_yaml(scenario))
        result.truth.write_tum(staging / "truth.tum")
        result.truth.save_npz(staging / "truth.npz")
        write_metrics(result.metrics, staging / "metrics.json")
        write_sensor_logs(result.sensor_log, staging)
        _replace_dir(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return result


def write_sensor_logs(log: SensorLog, folder: Path) -> None:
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


def _replace_dir(new: Path, target: Path) -> None:
    """Move ``new`` to ``target``; an existing ``target`` is removed only after the move."""
    if not target.exists():
        new.rename(target)
        return
    old = target.with_name(f".{target.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    target.rename(old)
    new.rename(target)
    shutil.rmtree(old, ignore_errors=True)
