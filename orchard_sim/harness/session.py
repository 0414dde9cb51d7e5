"""The simulation and the sensors of a scenario, wired together and reset.

A run, the Gymnasium environment and the conformance tests all step a :class:`Session`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from orchard_sim.config import Scenario, ScenarioError
from orchard_sim.robot.drive import SkidSteerDrive, Twist
from orchard_sim.sensors.suite import SensorSuite
from orchard_sim.sim.clock import SimClock
from orchard_sim.sim.loop import Simulation
from orchard_sim.sim.scheduler import Delivery, Scheduler
from orchard_sim.world.build import build_model, hard_geom_kinds, pose_like
from orchard_sim.world.geometry import Primitives, static_primitives
from orchard_sim.world.ground import GroundPatches
from orchard_sim.world.layout import OrchardLayout
from orchard_sim.world.obstacles import place_obstacles
from orchard_sim.world.tiling import AUTO_TREES, PhysicsTiles, TiledPhysics


class Session:
    """The simulation and the sensors of a scenario, wired together and reset.

    The scenario's ``obstacles:`` are placed here: :attr:`layout` is the orchard with today's
    static obstacles, :attr:`course` the moving ones.

    Args:
        scenario: The scenario.
        layout: Its orchard.
        start_xy_yaw: Where the robot starts (world x, y in metres, yaw in radians).
        keep_lidar_points: Keep every LiDAR scan's returns in the sensor log (see
            :class:`~orchard_sim.sensors.suite.SensorSuite`).

    Raises:
        ScenarioError: If an obstacle names an alley the orchard does not have.
    """

    def __init__(
        self,
        scenario: Scenario,
        layout: OrchardLayout,
        start_xy_yaw: tuple[float, float, float],
        keep_lidar_points: bool = True,
    ) -> None:
        camera = scenario.sensors.camera
        try:
            layout, self.course = place_obstacles(layout, scenario.obstacles)
        except ValueError as error:
            raise ScenarioError(f"obstacles: {error}") from None
        self.layout = layout
        tiled = scenario.sim.physics_tiling == "on" or (
            scenario.sim.physics_tiling == "auto" and len(layout.planted.tree_xy_m) > AUTO_TREES
        )

        def compile_model(static: Primitives | None = None) -> mujoco.MjModel:
            return build_model(
                layout,
                scenario.robot,
                start_xy_yaw,
                scenario.sim.physics_step_s,
                camera.render_profile,
                (camera.width_px, camera.height_px),
                self.course,
                static,
            )

        def kinds_of(model: mujoco.MjModel) -> dict[int, str]:
            return hard_geom_kinds(model, layout, self.course)

        self.tiling = (
            TiledPhysics(PhysicsTiles(static_primitives(layout)), compile_model) if tiled else None
        )
        """The physics windows of a tiled orchard (:mod:`orchard_sim.world.tiling`), or None."""
        model = (
            compile_model()
            if self.tiling is None
            else self.tiling.model_for(np.array(start_xy_yaw[:2]))
        )
        assert model is not None
        clock = SimClock(scenario.sim.physics_step_s, scenario.sim.control_rate_hz)
        self.scheduler = Scheduler(clock.physics_step_s)
        ground = scenario.realism.active("ground")
        self.sim = Simulation(
            model,
            clock,
            SkidSteerDrive(scenario.robot, clock.control_period_s),
            layout.terrain,
            self.scheduler,
            ground=None
            if ground is None
            else GroundPatches(ground, layout.terrain.friction, scenario.seed),
            course=self.course,
            hard_kinds=kinds_of(model),
            tiling=self.tiling,
            kinds_of=kinds_of,
        )
        self._compile_whole = compile_model
        self._whole: tuple[mujoco.MjModel, mujoco.MjData] | None = None
        camera_scene = None
        if self.tiling is not None and camera.enabled:
            camera_scene = self._whole_block()  # the camera renders the whole block
        self.suite = SensorSuite(
            scenario,
            model,
            self.sim.data,
            layout,
            course=self.course,
            camera_scene=camera_scene,
            keep_lidar_points=keep_lidar_points,
        )
        self.suite.attach(self.scheduler)
        self.sim.on_physics_step = self.suite.context.record
        self.sim.on_rebind.append(self.suite.context.rebind)
        self.start_xy_yaw = start_xy_yaw
        self.kidnaps = sorted(
            (f for f in scenario.faults if f.kind == "kidnap"), key=lambda f: f.start_s
        )
        self.reset()

    def _whole_block(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if self._whole is None:
            whole = self.sim.model if self.tiling is None else self._compile_whole()
            self._whole = (whole, mujoco.MjData(whole))
        return self._whole

    def view(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """The whole orchard with the robot and the movers where they are now, to render.

        Data of its own (the simulation's is left as ``mj_step`` left it, one step old), on
        the simulation's model, or in a tiled orchard on a model of the whole block (compiled
        at the first call).
        """
        model, data = self._whole_block()
        pose_like(model, data, self.sim.data)
        return model, data

    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0 at the start pose, the sensors powered on with ``seed``'s noise."""
        self.sim.reset(self.start_xy_yaw)
        self.suite.reset(seed)
        self._kidnaps_left = list(self.kidnaps)

    def step(self, command: Twist) -> list[Delivery]:
        """One control period; readings that arrived are kept in the sensor log and returned.

        A reading still being made on another thread (the camera's) is waited for when the
        consumer first reads ``delivery.reading``, and put in the log at the next step. A
        kidnap (``faults``) due by now moves the robot before the period is stepped.
        """
        self.suite.settle()
        while self._kidnaps_left and self._kidnaps_left[0].start_s <= self.sim.clock.time_s:
            kidnap = self._kidnaps_left.pop(0)
            self.sim.displace(kidnap.offset_m, np.radians(kidnap.yaw_deg))
        self.sim.step(command)
        deliveries = self.scheduler.ready(self.sim.clock.time_s)
        for delivery in deliveries:
            self.suite.record(delivery.name, delivery.made)
        return deliveries

    def close(self) -> None:
        """Settle the sensor log and release the sensors' resources (the camera's renderer)."""
        try:
            self.suite.settle()
        finally:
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
