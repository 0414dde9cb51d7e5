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

from orchard_sim.config import Scenario, ScenarioError, scenario_to_yaml
from orchard_sim.robot.drive import SkidSteerDrive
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


@dataclass(frozen=True)
class RunResult:
    """What a run produced."""

    metrics: dict[str, Metric]
    truth: GroundTruth
    warnings: tuple[str, ...]
    sensor_log: SensorLog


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
    model = build_model(layout, scenario.robot, route.start_xy_yaw, scenario.sim.physics_step_s)
    clock = SimClock(scenario.sim.physics_step_s, scenario.sim.control_rate_hz)
    drive = SkidSteerDrive(scenario.robot, clock.control_period_s)
    scheduler = Scheduler(clock.physics_step_s)
    sim = Simulation(model, clock, drive, layout.terrain, scheduler)
    suite = SensorSuite(scenario, model, sim.data, layout)
    suite.attach(scheduler)
    sim.on_physics_step = suite.context.record
    sim.reset(route.start_xy_yaw)
    suite.reset()
    driver = ScriptedDriver(route, scenario.robot, scenario.route.lookahead_m)

    wall_start = time.perf_counter()
    try:
        while not driver.finished and clock.time_s < scenario.sim.max_duration_s:
            state = sim.state
            sim.step(driver.command(state.position_m[:2], state.yaw_rad))
            for delivery in scheduler.ready(clock.time_s):
                suite.record(delivery.name, delivery.reading)
    finally:
        suite.close()
    wall = time.perf_counter() - wall_start

    truth = sim.truth()
    metrics = run_metrics(truth, sim.collisions, wall, route.length_m, driver.finished)
    metrics.update(sensor_metrics(suite.log))
    return RunResult(metrics, truth, tuple(sim.warnings()), suite.log)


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
        _replace_dir(staging, out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return result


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
