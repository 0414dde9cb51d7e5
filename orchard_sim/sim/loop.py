"""The simulation loop: fixed physics steps, a control period, sensors, ground truth."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from nav_stack.geometry import yaw_of
from orchard_sim.robot.drive import SkidSteerDrive, Twist
from orchard_sim.robot.scout import RIDE_HEIGHT_M, ROBOT_PREFIX, WHEEL_NAMES
from orchard_sim.sim.clock import SimClock
from orchard_sim.sim.scheduler import Scheduler
from orchard_sim.sim.truth import GroundTruth, TruthRecorder
from orchard_sim.world.build import geom_categories
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.ground import GroundPatches
from orchard_sim.world.obstacles import ObstacleCourse
from orchard_sim.world.terrain import Terrain
from orchard_sim.world.tiling import TiledPhysics, carry_state

SETTLE_MAX_S = 3.0
"""Longest the robot is let settle onto the ground at reset, before the clock starts."""

SETTLE_SPEED_MPS = 1e-3
"""At rest: the body's speed below this, and its turn rate below ``SETTLE_RATE_RADPS``."""

SETTLE_RATE_RADPS = 1e-4
"""0.006 deg/s: under what a second of the IMU's gyro noise lets an alignment resolve."""


@dataclass(frozen=True)
class RobotState:
    """True state of base_link now (world ENU; angular velocity in the body frame)."""

    time_s: float
    position_m: np.ndarray
    quat_wxyz: np.ndarray
    linear_velocity_mps: np.ndarray
    angular_velocity_radps: np.ndarray

    @property
    def yaw_rad(self) -> float:
        """Heading of the body x axis."""
        return yaw_of(self.quat_wxyz)


class Simulation:
    """Steps a compiled orchard model under twist commands and records ground truth.

    Args:
        model: A model from :func:`orchard_sim.world.build.build_model`.
        clock: Physics step and control period (the model's timestep must match).
        drive: Maps twist commands to wheel speeds.
        terrain: The ground, to stand the robot on at reset.
        scheduler: Sensor tasks; ticked every physics step. Optional.
        on_physics_step: Called with the time after every physics step (before the scheduler
            is ticked), e.g. ``SensorContext.record``. Optional.
        ground: Friction patches (field realism): each tyre grips with the friction of the
            patch under it, updated every control period. None: the model's one friction.
        course: Moving obstacles (bound to this model), put where their paths have them
            before every physics step.
        hard_kinds: What each hard geom is (geom id -> ``tree``, ``post``, ``bin``, ...), to
            count collisions by kind; by default every hard geom counts as ``obstacle``.
        tiling: A tiled orchard's physics windows (:mod:`orchard_sim.world.tiling`); ``model``
            is then the window around the start. The window follows the robot: ``model`` and
            ``data`` are replaced (the state carried over) and ``on_rebind`` is called.
        kinds_of: ``hard_kinds`` of a window's model (tiled orchards).

    Raises:
        ValueError: If the model's timestep differs from the clock's physics step.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        clock: SimClock,
        drive: SkidSteerDrive,
        terrain: Terrain,
        scheduler: Scheduler | None = None,
        on_physics_step: Callable[[float], None] | None = None,
        ground: GroundPatches | None = None,
        course: ObstacleCourse | None = None,
        hard_kinds: dict[int, str] | None = None,
        tiling: TiledPhysics | None = None,
        kinds_of: Callable[[mujoco.MjModel], dict[int, str]] | None = None,
    ) -> None:
        if abs(model.opt.timestep - clock.physics_step_s) > 1e-12:
            raise ValueError(
                f"model timestep {model.opt.timestep} s differs from the clock's "
                f"{clock.physics_step_s} s"
            )
        self.model = model
        self.data = mujoco.MjData(model)
        self.clock = clock
        self.drive = drive
        self.terrain = terrain
        self.scheduler = scheduler
        self.on_physics_step = on_physics_step
        self.course = course if course is not None and len(course) else None
        self._hard_kinds = hard_kinds or {}
        self.tiling = tiling
        self._kinds_of = kinds_of
        self.on_rebind: list[Callable[[mujoco.MjModel, mujoco.MjData], None]] = []
        """Called with the new model and data when a tiled orchard's physics window moves."""
        self._touching: set[int] = set()
        self.collisions = 0
        self.collisions_by_kind: dict[str, int] = {}
        """Contacts begun with each kind of thing (``tree``, ``post``, ``person``, ...)."""
        self._recorder = TruthRecorder()
        self.settle_s = 0.0
        """How long the robot took to come to rest at the last reset (before t = 0)."""
        self.ground = ground
        self._bind(model)

    def _bind(self, model: mujoco.MjModel) -> None:
        """Look up the robot's joints, actuators and geoms, and what is hard, in ``model``."""
        self._base = model.body(f"{ROBOT_PREFIX}base_link").id
        root = model.joint(f"{ROBOT_PREFIX}root")
        self._qpos = root.qposadr[0]
        self._qvel = root.dofadr[0]
        self._wheel_dofs = np.array(
            [model.joint(f"{ROBOT_PREFIX}wheel_{name}").dofadr[0] for name in WHEEL_NAMES]
        )
        self._actuators = np.array(
            [model.actuator(f"{ROBOT_PREFIX}wheel_{name}").id for name in WHEEL_NAMES]
        )
        categories = geom_categories(model)
        self._is_robot = categories == GeomCategory.ROBOT
        self._is_hard = np.isin(
            categories, [GeomCategory.TREE, GeomCategory.POST, GeomCategory.OBSTACLE]
        )
        self._tyres = np.array(
            [model.geom(f"{ROBOT_PREFIX}wheel_{name}").id for name in WHEEL_NAMES]
        )
        self._wheel_bodies = np.array(
            [model.body(f"{ROBOT_PREFIX}wheel_{name}").id for name in WHEEL_NAMES]
        )
        if self.ground is not None:
            # The tyre's friction decides each tyre-ground contact (MuJoCo takes the geom of
            # higher priority, else the larger friction of the two).
            model.geom_priority[self._tyres] = 1

    def _follow(self) -> None:
        """Tiled orchard: move the physics window when the robot has left its tile."""
        if self.tiling is None:
            return
        model = self.tiling.model_for(self.data.qpos[self._qpos : self._qpos + 2])
        if model is None:
            return
        old_model, old_tyres = self.model, self._tyres
        touching = {old_model.geom(g).name for g in self._touching}
        self.data = carry_state(old_model, self.data, model)
        self.model = model
        self._bind(model)
        model.geom_friction[self._tyres] = old_model.geom_friction[old_tyres]
        if self._kinds_of is not None:
            self._hard_kinds = self._kinds_of(model)
        if self.course is not None:
            self.course.bind(model)
        names = {model.geom(int(g)).name: int(g) for g in np.flatnonzero(self._is_hard)}
        self._touching = {names[n] for n in touching if n in names}
        for rebind in self.on_rebind:
            rebind(model, self.data)

    def _grip(self) -> None:
        """Each tyre takes the friction of the ground patch under its wheel."""
        assert self.ground is not None
        under = self.data.xpos[self._wheel_bodies, :2]
        self.model.geom_friction[self._tyres, 0] = self.ground.friction_at(under)

    def reset(self, start_xy_yaw: tuple[float, float, float] | None = None) -> None:
        """Back to t = 0 with the robot at rest, optionally at a new start pose."""
        mujoco.mj_resetData(self.model, self.data)
        if start_xy_yaw is not None:
            x, y, yaw = start_xy_yaw
            z = float(self.terrain.height_at(np.array([x, y]))) + RIDE_HEIGHT_M + 0.01
            self.data.qpos[self._qpos : self._qpos + 7] = [
                x,
                y,
                z,
                np.cos(yaw / 2),
                0.0,
                0.0,
                np.sin(yaw / 2),
            ]
        self._follow()
        mujoco.mj_forward(self.model, self.data)
        self.drive.reset()  # before the settle: it holds the wheels with a zero command
        self._settle()
        self.clock.reset()
        if self.scheduler is not None:
            self.scheduler.reset()
        self._touching.clear()
        self.collisions = 0
        self.collisions_by_kind = {}
        if self.course is not None:
            self.course.reset()
            self.course.place(self.data, 0.0)
            mujoco.mj_forward(self.model, self.data)
        self._recorder = TruthRecorder()
        self._record()

    def _settle(self) -> None:
        """Let the robot come to rest on the ground, then start the clock from there.

        The robot is put down level, 1 cm above the terrain under its centre; on rough ground
        it drops and rocks onto its wheels for about half a second (measured: 2 deg/s of roll
        for 0.3 s, 0.2 m/s down). A real robot is at rest when it is switched on, and an
        alignment that averaged the rocking took it for gyro bias (0.6 deg/s of roll: the
        tilt drifted 1.5 deg in 4 s). The wheels are held (a zero command) while it settles,
        for at most ``SETTLE_MAX_S`` (1-2 s on the shipped orchards); then the time is set back
        to 0 with the robot where it came to rest. Nothing is sensed or recorded meanwhile.
        """
        d = self.data
        d.ctrl[self._actuators] = self.drive.command(Twist(0.0, 0.0))
        if self.ground is not None:
            self._grip()
        steps = round(SETTLE_MAX_S / self.model.opt.timestep)
        still = 0  # consecutive checks at rest: a rocking body passes through zero rate
        for _ in range(0, steps, 10):
            mujoco.mj_step(self.model, self.data, nstep=10)
            speed = float(np.linalg.norm(d.qvel[self._qvel : self._qvel + 3]))
            rate = float(np.linalg.norm(d.qvel[self._qvel + 3 : self._qvel + 6]))
            still = still + 1 if speed < SETTLE_SPEED_MPS and rate < SETTLE_RATE_RADPS else 0
            if still == 10:
                break
        self.settle_s = float(d.time)
        d.time = 0.0
        mujoco.mj_forward(self.model, self.data)

    @property
    def state(self) -> RobotState:
        """The robot's true state now."""
        d = self.data
        return RobotState(
            time_s=self.clock.time_s,
            position_m=d.qpos[self._qpos : self._qpos + 3].copy(),
            quat_wxyz=d.qpos[self._qpos + 3 : self._qpos + 7].copy(),
            linear_velocity_mps=d.qvel[self._qvel : self._qvel + 3].copy(),
            angular_velocity_radps=d.qvel[self._qvel + 3 : self._qvel + 6].copy(),
        )

    def displace(self, offset_m: tuple[float, float], yaw_rad: float) -> None:
        """Move the robot now, as someone lifting it and putting it down (a kidnap).

        Args:
            offset_m: How far, in the robot's own frame (forward, left).
            yaw_rad: How far it is turned about the vertical (counter-clockwise).

        It keeps its height above the ground and its velocity in its own frame; no sensor
        feels the move (the IMU's readings come from MuJoCo's accelerometer and gyro, which
        a change of ``qpos`` does not touch).
        """
        q = self.data.qpos[self._qpos : self._qpos + 7]
        yaw = float(yaw_of(q[3:7]))
        c, s = np.cos(yaw), np.sin(yaw)
        forward, left = offset_m
        old_xy = q[:2].copy()
        new_xy = old_xy + np.array([c * forward - s * left, s * forward + c * left])
        lift = float(self.terrain.height_at(new_xy)) - float(self.terrain.height_at(old_xy))
        turn = np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, turn, q[3:7].copy())
        q[:2] = new_xy
        q[2] += lift
        q[3:7] = quat
        v = self.data.qvel[self._qvel : self._qvel + 2]
        cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
        v[:] = [cy * v[0] - sy * v[1], sy * v[0] + cy * v[1]]
        self._follow()
        mujoco.mj_forward(self.model, self.data)

    def _give_way(self) -> None:
        """Let the movers that yield see where the robot is (its true pose)."""
        assert self.course is not None
        q = self.data.qpos[self._qpos : self._qpos + 7]
        self.course.give_way(self.clock.time_s, q[:2].copy(), float(yaw_of(q[3:7])))

    def step(self, command: Twist) -> None:
        """Apply a command for one control period (several physics steps).

        Contacts with trunks, posts and brackets are checked once per control period.
        """
        self._follow()
        self.data.ctrl[self._actuators] = self.drive.command(command)
        if self.course is not None and self.course.yields:
            self._give_way()  # once a control period: a person's reaction is no quicker
        if self.ground is not None:
            self._grip()
        if self.scheduler is None and self.course is None:
            mujoco.mj_step(self.model, self.data, nstep=self.clock.steps_per_control)
            self.clock.advance(self.clock.steps_per_control)
        else:
            for _ in range(self.clock.steps_per_control):
                if self.course is not None:
                    self.course.place(self.data, self.clock.time_s)
                mujoco.mj_step(self.model, self.data)
                self.clock.advance()
                if self.on_physics_step is not None:
                    self.on_physics_step(self.clock.time_s)
                if self.scheduler is not None:
                    self.scheduler.tick(self.clock.physics_steps)
        self._count_collisions()
        self._record()

    def _count_collisions(self) -> None:
        """Count each contact begun between the robot and a trunk, leader, post or bracket."""
        ncon = self.data.ncon
        if ncon == 0:
            if self._touching:
                self._touching.clear()
            return
        geoms = self.data.contact.geom[:ncon]
        robot_first = self._is_robot[geoms[:, 0]]
        other = np.where(robot_first, geoms[:, 1], geoms[:, 0])
        involved = robot_first | self._is_robot[geoms[:, 1]]
        hits = set(other[involved & self._is_hard[other]].tolist())
        begun = hits - self._touching
        self.collisions += len(begun)
        for geom in begun:
            kind = self._hard_kinds.get(geom, "obstacle")
            self.collisions_by_kind[kind] = self.collisions_by_kind.get(kind, 0) + 1
        self._touching = hits

    def _record(self) -> None:
        d = self.data
        self._recorder.append(
            self.clock.time_s,
            d.qpos[self._qpos : self._qpos + 3],
            d.qpos[self._qpos + 3 : self._qpos + 7],
            d.qvel[self._qvel : self._qvel + 3],
            d.qvel[self._qvel + 3 : self._qvel + 6],
            d.qacc[self._qvel : self._qvel + 3],
            d.qvel[self._wheel_dofs],
        )

    def truth(self) -> GroundTruth:
        """Ground truth recorded since reset, one sample per control period."""
        return self._recorder.freeze()

    def warnings(self) -> list[str]:
        """MuJoCo warnings raised so far (names of the warning kinds with a count)."""
        out = []
        for i, warning in enumerate(self.data.warning):
            if warning.number > 0:
                out.append(f"{mujoco.mjtWarning(i).name} x{warning.number}")
        return out
