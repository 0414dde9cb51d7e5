"""Obstacles in the alleys: in the world and every sensor, detected, avoided, scored."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from nav_stack.geometry import quat_to_matrix
from nav_stack.messages import PoseEstimate
from nav_stack.perception.obstacles import LidarObstacleDetector, ObstacleTracker, RowLines
from orchard_sim.config import ScenarioError, scenario_from_dict
from orchard_sim.harness.closed_loop import drive_closed_loop
from orchard_sim.harness.session import Session, start_pose
from orchard_sim.robot.drive import Twist
from orchard_sim.seeding import world_rng
from orchard_sim.world import make_layout
from orchard_sim.world.geometry import GeomCategory

ORCHARD = {"n_rows": 3, "trees_per_row": 12}


def course(obstacles: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    """A one-alley run at 1.0 m/s with the obstacle-avoiding local planner."""
    out: dict[str, Any] = {
        "orchard": ORCHARD,
        "route": {"alleys": [0]},
        "robot": {"speed_mps": 1.0},
        "sensors": {"camera": {"enabled": False}},
        # The local planner is tested, not the localizer: the controller drives on what the
        # estimate says (the ideal profile's float fixes make gnss_ins_ekf state 0.64-0.7 m,
        # where its stop on a doubtful estimate would hold the robot for 63 % of the run).
        "nav": {
            "localizer": "gnss_ins_ekf",
            "local_planner": "obstacle_avoidance",
            "controller_params": {"max_position_sd_m": None},
        },
        "obstacles": obstacles,
    }
    out.update(extra)
    return out


def test_bad_obstacle_fields_are_named() -> None:
    with pytest.raises(ScenarioError, match=r"obstacles\.0\.kind"):
        scenario_from_dict(course([{"kind": "cow", "alley": 0, "along_m": 3.0}]), "s.yaml")
    with pytest.raises(ScenarioError, match=r"obstacles = .*alley 5"):
        scenario_from_dict(course([{"kind": "bin", "alley": 5, "along_m": 3.0}]), "s.yaml")
    with pytest.raises(ScenarioError, match=r"obstacles\.0\.speed_mps"):
        scenario_from_dict(
            course([{"kind": "person", "alley": 0, "along_m": 3.0, "speed_mps": -1.0}]), "s.yaml"
        )


def test_a_crossing_person_is_in_each_lidar_ray_where_it_is_at_that_rays_time() -> None:
    """A person walks across 6 m ahead of a standing robot at 1.5 m/s (15 cm per sweep)."""
    scenario = scenario_from_dict(
        course(
            [
                {
                    "kind": "person",
                    "alley": 0,
                    "along_m": 4.5,
                    "offset_m": -2.0,
                    "path": [{"along_m": 4.5, "offset_m": 2.0}],
                    "speed_mps": 1.5,
                }
            ],
            sensors={"camera": {"enabled": False}, "gnss": {"enabled": False}},
        )
    )
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))
    session = Session(scenario, layout, start_pose(layout, scenario))
    mover = session.course.movers[0]
    radius = 0.5 * mover.size_m[0]
    exact, at_start, seen = [], [], 0
    try:
        for _ in range(15):
            for delivery in session.step(Twist(0.0, 0.0)):
                if delivery.name != "lidar":
                    continue
                scan = delivery.reading
                labels = session.suite.log.truth["lidar"][-1]
                person = labels.category == GeomCategory.OBSTACLE
                if person.sum() < 20:
                    continue
                seen += 1
                state = session.sim.state  # standing still: the pose of every firing
                ext = scan.extrinsics
                base = scan.points_m[person] @ quat_to_matrix(ext.quat_wxyz).T
                world = (base + ext.translation_m) @ quat_to_matrix(state.quat_wxyz).T
                world += state.position_m
                fired = scan.stamp_s + scan.time_offset_s[person]
                xy, _ = mover.xy_yaw_at(fired)
                xy0, _ = mover.xy_yaw_at(np.full(len(fired), scan.stamp_s))
                exact.append(np.abs(np.linalg.norm(world[:, :2] - xy, axis=1) - radius))
                at_start.append(np.abs(np.linalg.norm(world[:, :2] - xy0, axis=1) - radius))
    finally:
        session.close()
    assert seen >= 3
    exact_err, start_err = np.concatenate(exact), np.concatenate(at_start)
    # Range noise (2 cm SD) is all that is left at the ray's time; at the sweep's start the
    # person is up to 15 cm off.
    assert np.median(exact_err) < 0.03
    assert np.median(start_err) > 2.0 * np.median(exact_err)


def _estimate(session: Session) -> PoseEstimate:
    state = session.sim.state
    return PoseEstimate(
        state.time_s, state.position_m, state.quat_wxyz, np.eye(6), "rtk", state.linear_velocity_mps
    )


def _detections(scenario_dict: dict[str, Any], seconds: float, speed: float) -> list[Any]:
    """Confirmed tracks over a drive along alley 0 on the true pose (perception alone)."""
    from orchard_sim.harness.nav_setup import vector_map_for
    from orchard_sim.seeding import survey_rng

    scenario = scenario_from_dict(scenario_dict)
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))
    session = Session(scenario, layout, start_pose(layout, scenario))
    vector_map = vector_map_for(scenario, layout, survey_rng(scenario.seed).spawn(2)[1])
    detector = LidarObstacleDetector(RowLines(vector_map))
    tracker = ObstacleTracker()
    found = []
    try:
        while session.sim.clock.time_s < seconds:
            for delivery in session.step(Twist(speed, 0.0)):
                if delivery.name == "lidar":
                    scan = delivery.reading
                    clusters = detector.detect(scan, _estimate(session))
                    tracks = tracker.update(scan.stamp_s + 0.5 * scan.sweep_duration_s, clusters)
                    found.append((session.sim.state.position_m.copy(), tracks))
    finally:
        session.close()
    return found


def test_a_small_obstacle_8_m_ahead_is_detected() -> None:
    """A 0.3 m crate (0.5 m tall) stands 8 m ahead of a standing robot."""
    found = _detections(
        course([{"kind": "box", "alley": 0, "along_m": 6.5, "size_m": [0.3, 0.3, 0.5]}]),
        1.5,
        0.0,
    )
    robot, tracks = found[-1]
    centre = np.array([robot[0] + 8.0, robot[1]])
    near = [t for t in tracks if np.linalg.norm(t.position_m - centre) < 0.4]
    assert len(near) == 1
    assert len(tracks) == 1  # and nothing else


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_obstacle_is_raised_on_trunks_posts_or_leaves(seed: int) -> None:
    """Driving a whole alley with nothing in it: no track within the alley, at any scan."""
    found = _detections({**course([]), "seed": seed}, 36.0, 1.0)
    assert len(found) > 300
    false = sum(len(tracks) for _, tracks in found)
    assert false == 0


def test_zero_collisions_passing_an_obstacle_with_room_beside_it() -> None:
    result = drive_closed_loop(
        scenario_from_dict(course([{"kind": "bin", "alley": 0, "along_m": 15.0, "offset_m": 0.6}]))
    )
    m = result.metrics
    assert m["collisions"].value == 0
    assert m["route_completed"].value == 1
    assert m["local_detour_fraction"].value > 0.1
    assert 0.3 < m["min_clearance_obstacles"].value < 1.2  # passed close, not far
    assert m["min_clearance"].value > 0.3  # and clear of the trees


BLOCK = {
    "kind": "box",
    "alley": 0,
    "along_m": 15.0,
    "size_m": [0.5, 4.6, 1.0],
    "remove_s": 30.0,
}


def test_a_blocked_alley_stops_the_robot_until_the_obstacle_is_taken_away() -> None:
    from orchard_sim.harness.run import simulate

    result = simulate(scenario_from_dict(course([BLOCK])))
    m = result.metrics
    # The same route without the barrier, driven beside it: the wait is the time lost.
    assert m["clear_duration_s"].value < m["duration_s"].value
    assert 10.0 < m["time_lost_s"].value < 25.0
    assert m["collisions"].value == 0
    assert m["route_completed"].value == 1
    assert m["stops"].value >= 1
    assert m["local_wait_fraction"].value > 0.1
    # It waited before the barrier, until it was taken away at 30 s.
    truth = result.truth
    barrier_x = result.layout.lanes[0].points_xy_m[0, 0] + 16.5
    before = truth.time_s < 29.0
    assert np.max(truth.position_m[before, 0]) < barrier_x - 0.25 - 0.465


def test_without_the_local_planner_the_robot_runs_into_the_barrier() -> None:
    """The check above can fail: the plain path follower drives into it."""
    result = drive_closed_loop(
        scenario_from_dict(
            course(
                [BLOCK],
                nav={"localizer": "gnss_ins_ekf", "controller_params": {"max_position_sd_m": None}},
                sim={"max_duration_s": 40.0},
            )
        )
    )
    assert result.metrics["collisions_box"].value >= 1


def test_zero_collisions_with_a_person_crossing_ahead() -> None:
    person = {
        "kind": "person",
        "alley": 0,
        "along_m": 13.5,
        "offset_m": -4.0,
        "path": [{"along_m": 13.5, "offset_m": 4.0}],
        "start_s": 12.0,
    }
    result = drive_closed_loop(scenario_from_dict(course([person])))
    m = result.metrics
    assert m["collisions"].value == 0
    assert m["route_completed"].value == 1
    assert m["stops"].value >= 1
    assert m["min_clearance_obstacles"].value > 0.5


@pytest.mark.parametrize("name", ["follow_path", "obstacle_avoidance"])
def test_local_planners_pass_the_conformance_check(name: str) -> None:
    from nav_stack import registry
    from nav_stack.conformance import check_local_planner
    from nav_stack.messages import Mission
    from orchard_sim.harness.nav_setup import nav_context, vector_map_for
    from orchard_sim.seeding import survey_rng

    scenario = scenario_from_dict(
        course([{"kind": "bin", "alley": 0, "along_m": 6.0, "offset_m": 0.6}])
    )
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))
    session = Session(scenario, layout, start_pose(layout, scenario))
    vector_map = vector_map_for(scenario, layout, survey_rng(scenario.seed).spawn(2)[1])
    context = nav_context(scenario, session.sim.model, None)
    steps = []
    try:
        for _ in range(40):
            deliveries = session.step(Twist(1.0, 0.0))
            steps.append(([d.reading for d in deliveries], _estimate(session)))
    finally:
        session.close()
    x, y, yaw = start_pose(layout, scenario)
    path = registry.create("planner", "serpentine", context, {}).plan(
        vector_map, (x, y, yaw), Mission(alleys=(0,))
    )
    check_local_planner(
        lambda: registry.create("local_planner", name, context, {}), path, vector_map, steps
    )


def _camera_frame(obstacles: list[dict[str, Any]]) -> np.ndarray:
    scenario = scenario_from_dict(
        course(
            obstacles,
            sensors={"camera": {"enabled": True}, "gnss": {"enabled": False}},
            # No tags: the ideal camera renders only frames that can show one.
            orchard={**ORCHARD, "tags": {"enabled": False}},
        )
    )
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))
    session = Session(scenario, layout, start_pose(layout, scenario))
    try:
        session.step(Twist(0.0, 0.0))
        camera = next(s for s in session.suite.sensors if s.name == "camera")
        context = session.suite.context
        context.stamp_s = session.sim.clock.time_s
        frame = camera.measure(context, np.random.default_rng(0))
        assert frame is not None
        return frame.image_rgb.astype(float)
    finally:
        session.close()


def test_the_camera_renders_a_moving_obstacle() -> None:
    """A person (a mocap body, kept out of the static view-cone culling) 4 m ahead is seen."""
    person = {
        "kind": "person",
        "alley": 0,
        "along_m": 2.5,
        "path": [{"along_m": 2.5, "offset_m": 3.0}],
        "start_s": 100.0,
    }
    with_person, without = _camera_frame([person]), _camera_frame([])
    h, w, _ = with_person.shape
    centre = (slice(h // 2 - 20, h // 2 + 20), slice(w // 2 - 10, w // 2 + 10))
    # The person (blue-grey, 0.20, 0.30, 0.75) stands where the image shows the sky and the
    # far alley without it: it darkens the middle; the corner (ground, trees) is unchanged.
    assert np.abs(with_person[centre] - without[centre]).mean() > 30.0
    outside = (slice(0, 40), slice(0, 40))
    assert abs(with_person[outside].mean() - without[outside].mean()) < 3.0


def _walk_at_standing_robot(yield_m: float | None) -> tuple[float, int]:
    """A person walks head-on down the lane at a robot standing in it, for 8 s.

    Returns the smallest gap between the person and the chassis, and the collisions.
    """
    from orchard_sim.robot.scout import SCOUT, chassis_gaps_m

    person: dict[str, Any] = {
        "kind": "person",
        "alley": 0,
        "along_m": 5.0,
        "path": [{"along_m": -8.0, "offset_m": 0.0}],
    }
    if yield_m is not None:
        person["yield_m"] = yield_m
    scenario = scenario_from_dict(
        course([person], sensors={"camera": {"enabled": False}, "gnss": {"enabled": False}})
    )
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))
    session = Session(scenario, layout, start_pose(layout, scenario))
    mover = session.course.movers[0]
    gaps = []
    try:
        while session.sim.clock.time_s < 8.0:
            session.step(Twist(0.0, 0.0))
            state = session.sim.state
            xy, _ = mover.xy_yaw_at(state.time_s)
            gap = chassis_gaps_m(
                xy - state.position_m[:2], state.yaw_rad, SCOUT.length_m, SCOUT.width_m
            )
            gaps.append(float(gap[0]) - mover.half_width_m)
    finally:
        session.close()
    return min(gaps), session.sim.collisions


def test_a_person_does_not_walk_into_a_standing_robot() -> None:
    """People see the robot: the person stops yield_m (1.0 m) short of it and waits."""
    gap, collisions = _walk_at_standing_robot(None)
    assert collisions == 0
    # It stops when its body would come within 1.0 m of the chassis; one control period of
    # reaction (20 ms at 1.2 m/s: 2.4 cm).
    assert 0.95 < gap <= 1.0
    # A blind walker (yield_m: 0) walks into it: the check above can fail.
    gap, collisions = _walk_at_standing_robot(0.0)
    assert collisions >= 1
    assert gap < 0.05


def test_a_person_hides_the_trellis_wire_behind_them() -> None:
    """Field LiDAR (beam footprints catch wires, edges mix): no return through a person.

    The person stands 0.4 m in front of the left row, 6 m ahead, a mover (it starts walking
    only at 1000 s). The wires' visibility rays are cast against the static world only; a
    wire behind the person still competes with the person's return by power, and loses (it
    is farther and covers a sliver of the footprint): nothing behind the person is returned.
    """
    person = {
        "kind": "person",
        "alley": 0,
        "along_m": 6.0,
        "offset_m": 2.6,
        "path": [{"along_m": 6.0, "offset_m": 0.0}],
        "start_s": 1000.0,
    }
    scenario = scenario_from_dict(
        course(
            [person],
            sensors={"camera": {"enabled": False}, "gnss": {"enabled": False}},
            realism={"profile": "field"},
        )
    )
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))
    session = Session(scenario, layout, start_pose(layout, scenario))
    lidar = next(s for s in session.suite.sensors if s.name == "lidar")
    mover = session.course.movers[0]
    behind = hidden = aimed = 0
    try:
        for _ in range(3):
            session.step(Twist(0.0, 0.0))
        context = session.suite.context
        context.stamp_s = session.sim.clock.time_s
        for k in range(5):
            scan, labels = lidar.measure_labelled(context, np.random.default_rng(k))
            state = session.sim.state
            ext = scan.extrinsics
            origin = state.position_m + quat_to_matrix(state.quat_wxyz) @ ext.translation_m
            dirs = scan.points_m @ quat_to_matrix(ext.quat_wxyz).T
            dirs = dirs @ quat_to_matrix(state.quat_wxyz).T
            dirs /= np.linalg.norm(dirs, axis=1)[:, None]
            xy, _ = mover.xy_yaw_at(state.time_s)
            # Rays whose line passes through the person's body (below its top) before the hit.
            to = xy[0] - origin[:2]
            along = dirs[:, :2] @ to / np.maximum(np.linalg.norm(dirs[:, :2], axis=1) ** 2, 1e-9)
            closest = origin[:2] + along[:, None] * dirs[:, :2]
            z_there = origin[2] + along * dirs[:, 2]
            on_line = (
                (along > 0.0)
                & (np.linalg.norm(closest - xy[0], axis=1) < 0.5 * mover.size_m[0] - 0.05)
                & (z_there > 0.3)
                & (z_there < 1.6)
            )
            through = (
                (along > 0.0)
                & (np.linalg.norm(closest - xy[0], axis=1) < 0.5 * mover.size_m[0] - 0.05)
                & (z_there > 0.3)
                & (z_there < 1.6)
                & (scan.range_m > along + 0.3)
            )
            wire = labels.category == GeomCategory.WIRE
            behind += int(np.sum(through & wire))
            hidden += int(np.sum(through))
            aimed += int(np.sum(on_line))
            on_person = labels.category == GeomCategory.OBSTACLE
            assert np.all(labels.element[on_person] == mover.element)
    finally:
        session.close()
    assert aimed > 100  # the person is in view
    assert behind == 0
    assert hidden == 0  # nothing at all is seen through the person


def test_detours_that_meet_become_one_that_clears_both() -> None:
    """Two views 2.5 m apart that alone would pass on opposite sides (a far view of a limb's
    tip, and something beside the lane before it): the path must clear both at once.

    (Kept as two, the larger shift won station by station and led into the first one: the
    ICP study's kiss_icp_ins seed 2 drove into the fallen limb that way.)
    """
    from nav_stack import registry
    from nav_stack.messages import Mission
    from nav_stack.planning.local import offset_profile
    from orchard_sim.harness.nav_setup import nav_context, vector_map_for
    from orchard_sim.seeding import survey_rng

    scenario = scenario_from_dict(course([]))
    layout = make_layout(scenario.orchard, world_rng(scenario.seed))
    session = Session(scenario, layout, start_pose(layout, scenario))
    try:
        context = nav_context(scenario, session.sim.model, None)
    finally:
        session.close()
    vector_map = vector_map_for(scenario, layout, survey_rng(scenario.seed).spawn(2)[1])
    x, y, yaw = start_pose(layout, scenario)
    path = registry.create("planner", "serpentine", context, {}).plan(
        vector_map, (x, y, yaw), Mission(alleys=(0,))
    )
    planner = registry.create("local_planner", "obstacle_avoidance", context, {})
    planner.reset(path, vector_map)
    tip = planner._detour_around(20.0, 20.4, -0.85, -0.45)  # right of the lane: pass left
    other = planner._detour_around(17.5, 17.9, 0.4, 0.6)  # left of it: pass right
    assert tip is not None and other is not None
    assert tip.offset_m > 0.0 > other.offset_m
    changed, blocked = planner._commit([tip], 0.0)
    assert changed and blocked == np.inf
    changed, blocked = planner._commit([other], 0.0)
    assert changed and blocked == np.inf
    assert len(planner._detours) == 1
    stations = np.linspace(17.5, 20.4, 30)
    shift = offset_profile(stations, planner._detours, planner.ramp_m)
    band = 0.5 * context.footprint_width_m + planner.clearance_m
    # Left of everything (the side taken first), the chassis and its clearance included.
    assert np.all(shift >= 0.6 + band - 1e-9)
    # Something across the left half as well: no room left any more, the pass goes right.
    left = planner._detour_around(18.0, 18.4, 1.0, 2.4)
    assert left is not None
    changed, blocked = planner._commit([left], 0.0)
    assert changed and blocked == np.inf and len(planner._detours) == 1
    shift = offset_profile(stations, planner._detours, planner.ramp_m)
    assert np.all(shift <= -0.85 - band + 1e-9)
    # And across the right half too: neither side clears it all, the robot stops before it.
    right = planner._detour_around(18.0, 18.4, -2.4, -1.2)
    assert right is not None
    changed, blocked = planner._commit([right], 0.0)
    assert blocked == pytest.approx(17.5)
