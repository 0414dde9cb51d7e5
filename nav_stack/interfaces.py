"""The contracts between the parts of the navigation stack, as ``typing.Protocol``s.

A component is any object with these methods; it does not inherit from anything. The
registry (:mod:`nav_stack.registry`) builds them by name, and the conformance helpers
(:mod:`nav_stack.conformance`) check that one honours its contract.

Data flow each control period: the simulator (or a robot driver) hands the localizer every
sensor message that has arrived, in the order they arrived; asks it for its estimate; hands
the messages and the estimate to the local planner, which answers the path to follow now (the
planner's, or a detour from it) and a speed limit; the controller follows that path, and its
command is held to the limit.

Stamps and arrival: a message's ``stamp_s`` is the robot-clock time of what it measured (a
LiDAR sweep's *start*, a fix's epoch), and it arrives ``latency`` later (a sweep: at its end,
plus latency). Messages arrive in arrival order, so a message can be older than one handed
over before it, by at most its sensor's latency plus, for a sweep, its duration (100 ms at
10 Hz); messages of one sensor arrive in their stamp order. Stamps carry the clock errors of
the robot's drivers (a few ms) under field realism.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from nav_stack.messages import LocalPlan, Mission, NavContext, PoseEstimate, TwistCommand
from nav_stack.planning.path import PlannedPath
from nav_stack.planning.vector_map import VectorMap


@runtime_checkable
class Localizer(Protocol):
    """Estimates the robot's pose from sensor messages.

    A localizer consumes messages in arrival order (see the module docstring: it may ignore
    kinds it does not use, and must not crash on a message older than one it has seen or on
    gaps), answers its latest
    estimate, and says what the estimate rests on in :attr:`mode`. How long each
    :meth:`update` takes is measured by the caller.
    """

    name: str
    uses_ground_truth: bool

    def reset(self) -> None:
        """Forget everything: the state after construction."""

    def update(self, message: Any) -> None:
        """Take one message (a :data:`nav_stack.messages.SensorMessage`)."""

    def estimate(self) -> PoseEstimate | None:
        """The latest estimate, or None before the localizer has one."""

    @property
    def mode(self) -> str:
        """The current mode, e.g. ``rtk``, ``dead_reckoning``, ``lost``."""


@runtime_checkable
class Planner(Protocol):
    """Turns a mission into a path on the vector map."""

    name: str

    def plan(
        self, vector_map: VectorMap, start_xy_yaw: tuple[float, float, float], mission: Mission
    ) -> PlannedPath:
        """The path for ``mission`` from the robot's (estimated) start pose."""


@runtime_checkable
class Controller(Protocol):
    """Follows a path: an estimate in, a twist out, within the robot's limits."""

    name: str

    def reset(self, path: PlannedPath) -> None:
        """Start following ``path`` from its beginning."""

    def command(self, estimate: PoseEstimate | None, stamp_s: float) -> TwistCommand:
        """The twist for now; a stop when there is no estimate or the localizer is lost."""

    @property
    def finished(self) -> bool:
        """True once the end of the path is reached."""


@runtime_checkable
class LocalPlanner(Protocol):
    """Reacts to what is sensed: between the planner's path and the controller.

    It is reset on the planner's path; each control period it is handed every sensor message
    (:meth:`sense`, after the localizer) and asked for a :class:`LocalPlan` with the period's
    estimate. The run loop resets the controller whenever the plan's ``path`` is a new
    object, and scales the controller's command down to ``speed_limit_mps`` (keeping its
    curvature, never reversing).
    """

    name: str

    def reset(self, path: PlannedPath, vector_map: VectorMap) -> None:
        """Start from the planner's ``path`` (the vector map gives the rows)."""

    def sense(self, message: Any) -> None:
        """Take one sensor message (it may ignore kinds it does not use)."""

    def plan(self, estimate: PoseEstimate | None, stamp_s: float) -> LocalPlan:
        """The path to follow and the speed limit now."""


@runtime_checkable
class Perception(Protocol):
    """Turns a raw sensor message into observations (e.g. AprilTag detections)."""

    def detect(self, message: Any) -> Any:
        """Observations in the message."""


class ComponentFactory(Protocol):
    """What the registry stores: builds a component from the robot's context and parameters."""

    def __call__(self, context: NavContext, **params: Any) -> Any:
        """A new component."""
