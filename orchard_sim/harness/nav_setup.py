"""From a scenario to its navigation stack: what the robot is given, and the parts.

The robot is given its own calibration (sensor mounts, limits), the site's geodetic origin and
magnetic field, the surveyed tag map and the vector map built from the surveyed posts (or one
read from ``nav.vector_map_path``). Nothing here hands it ground truth: that goes only to a
localizer that declares ``uses_ground_truth`` (the oracle), through
:func:`ground_truth_message`, in the run loop. A prior map is built (or found) by
:mod:`orchard_sim.harness.prior_map` before the stack is built, and handed in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from nav_stack import registry
from nav_stack.messages import GroundTruthPose, Mission, NavContext, TagMap
from nav_stack.planning.vector_map import VectorMap, VectorMapError
from orchard_sim.config import Scenario, ScenarioError
from orchard_sim.robot.scout import SCOUT
from orchard_sim.sensors.calibration import robot_calibration
from orchard_sim.sensors.gnss import site_origin
from orchard_sim.sensors.suite import site_extrinsics
from orchard_sim.sim.loop import RobotState
from orchard_sim.world.layout import OrchardLayout
from orchard_sim.world.survey import surveyed_tag_map, surveyed_vector_map


@dataclass
class NavStack:
    """The scenario's localizer, planner and controller, and what they were given."""

    context: NavContext
    vector_map: VectorMap
    mission: Mission
    localizer: Any
    planner: Any
    controller: Any
    local_planner: Any = None


def nav_context(scenario: Scenario, model: mujoco.MjModel, tag_map: TagMap | None) -> NavContext:
    """What the robot knows of itself and its site: its calibration file and the mission.

    The mounts and the site's magnetic field are the belief side of
    :func:`~orchard_sim.sensors.calibration.robot_calibration` (equal to the world under ideal
    realism, off by a calibration's residual under field realism).
    """
    robot = scenario.robot
    calibration = robot_calibration(scenario)
    return NavContext(
        geodetic_origin=site_origin(scenario.sensors.gnss),
        magnetic_field_enu_t=np.array(calibration.magnetic_field_enu_t),
        gnss_antenna=calibration.believed("gnss_antenna", site_extrinsics(model, "gnss_antenna")),
        imu=calibration.believed("imu", site_extrinsics(model, "imu")),
        cruise_speed_mps=robot.speed_mps,
        turn_speed_mps=robot.turn_speed_mps,
        max_speed_mps=SCOUT.top_speed_mps,
        max_angular_rate_radps=robot.max_angular_rate_radps,
        max_accel_mps2=robot.max_accel_mps2,
        tag_map=tag_map,
    )


def vector_map_for(
    scenario: Scenario, layout: OrchardLayout, rng: np.random.Generator
) -> VectorMap:
    """The scenario's vector map: read from ``nav.vector_map_path``, or surveyed.

    Raises:
        ScenarioError: If the named map cannot be read.
    """
    path = scenario.nav.vector_map_path
    if path is None:
        vector_map = surveyed_vector_map(layout, scenario.nav.survey_error_m, rng)
        where = "the surveyed orchard"
    else:
        try:
            vector_map = VectorMap.load(path)
        except VectorMapError as error:
            raise ScenarioError(f"nav.vector_map_path: {error}") from None
        where = f"nav.vector_map_path: {path}"
    alleys = sorted({int(a) for a in vector_map.lane_alley if a >= 0})
    for alley in scenario.route.alleys:
        if alley not in alleys:
            raise ScenarioError(
                f"route.alleys: alley {alley} is not in {where} (its alleys: "
                f"{', '.join(map(str, alleys)) or 'none'})"
            )
    return vector_map


def needs_prior_map(scenario: Scenario) -> bool:
    """Whether a component the scenario names declares ``needs_map`` and is given no map.

    A map is given by ``nav.map_path`` or by a ``map_path`` in the component's parameters.
    """
    nav = scenario.nav
    if nav.map_path is not None:
        return False
    return any(
        getattr(registry.factory(kind, getattr(nav, kind)), "needs_map", False)
        and "map_path" not in getattr(nav, f"{kind}_params")
        for kind in registry.KINDS
    )


def build_nav_stack(
    scenario: Scenario,
    model: mujoco.MjModel,
    layout: OrchardLayout,
    survey_rng: np.random.Generator,
    prior_map_path: str | None = None,
) -> NavStack:
    """Build the components the scenario names, with the maps the robot is given.

    Args:
        scenario: The scenario.
        model: The compiled orchard (the robot's mounts are read from it as calibration).
        layout: The orchard, for its surveyed posts and tags.
        survey_rng: The survey-error stream.
        prior_map_path: The prior map for a component that ``needs_map``, when the scenario
            names none (``nav.map_path``).

    Raises:
        ScenarioError: Naming the ``nav`` field whose component or parameter is refused, or
            when a component needs a prior map and none is given.
    """
    tag_rng, map_rng = survey_rng.spawn(2)
    tag_map = surveyed_tag_map(layout, tag_rng) if len(layout.tags.tag_id) else None
    context = nav_context(scenario, model, tag_map)
    vector_map = vector_map_for(scenario, layout, map_rng)
    nav = scenario.nav
    parts = {}
    for kind in registry.KINDS:
        params = dict(getattr(nav, f"{kind}_params"))
        factory = registry.factory(kind, getattr(nav, kind))
        if getattr(factory, "needs_map", False) and "map_path" not in params:
            map_path = nav.map_path or prior_map_path
            if map_path is None:
                raise ScenarioError(
                    f"nav.{kind} = {getattr(nav, kind)!r} needs a prior map: set nav.map_path "
                    "or run it through orchard_sim.harness.run, which builds one"
                )
            params["map_path"] = map_path
        try:
            parts[kind] = registry.create(kind, getattr(nav, kind), context, params)
        except registry.RegistryError as error:
            raise ScenarioError(f"nav.{kind} = {getattr(nav, kind)!r}: {error}") from None
    route = scenario.route
    mission = Mission(alleys=tuple(route.alleys), goal_xy_m=route.goal_xy_m)
    return NavStack(
        context,
        vector_map,
        mission,
        parts["localizer"],
        parts["planner"],
        parts["controller"],
        parts["local_planner"],
    )


def ground_truth_message(state: RobotState) -> GroundTruthPose:
    """The true pose as a message, for localizers that declare ``uses_ground_truth`` only."""
    return GroundTruthPose(
        state.time_s, state.position_m, state.quat_wxyz, state.linear_velocity_mps
    )
