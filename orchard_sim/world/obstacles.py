"""Obstacles in the alleys today: bins, fallen branches, trailers, ladders, people, vehicles.

A scenario's ``obstacles:`` are not part of the orchard (its prior map never shows them).
Those that stand still for the whole run join the static world (:class:`Obstacle` in the
layout: physics, the ray-casting BVH, the camera). Those that move or are taken away are
kinematic: a MuJoCo mocap body each (it pushes the robot, and a contact counts as a
collision), set to where its path has it at every physics step, and cast analytically by
the LiDAR and the GNSS sky at each ray's own time (:meth:`ObstacleCourse.cast`), so the static
BVH stays static.

Sizes by kind (length, width, height), from what stands in a pear orchard:

- ``bin``: a plastic fruit bin, 1.2 x 1.1 x 0.75 m (the 47 x 44 x 30 in. standard);
- ``branch``: a fallen scaffold limb with its side shoots, 2.0 m long, 0.35 m high and wide,
  lying across the alley (a square beam; a bare 0.25 m limb shows 12 cm above two weeks'
  grass, under the detector's band);
- ``trailer``: a bin trailer, 3.0 x 1.6 x 1.1 m;
- ``ladder``: a tripod orchard ladder's footprint and height, 1.2 x 0.6 x 2.4 m (as a solid
  box: the real one is mostly air, so the simulated one is easier to see);
- ``person``: a capsule 0.45 m across, 1.75 m tall, walking at 1.2 m/s;
- ``vehicle``: a utility vehicle, 2.6 x 1.4 x 1.6 m, at 1.5 m/s.

People and drivers are not blind: a mover stops on its path while the robot's chassis is
within ``yield_m`` ahead of it (person 1.0 m, vehicle 3.0 m: the gap it keeps from the
chassis; looked at once a control period) and goes on once the robot is
out of its way, so a robot that stands still is not walked into (a robot that drives into a
person's side still is). Its path is then walked on a :class:`PathClock` that stands still
while it waits; everything that asks where a mover is (the physics, the LiDAR and GNSS rays,
the scoring) asks through that clock. A mover and the robot waiting for each other wait for
good (a person walking head-on at a robot that stops for them): such a run times out.

A moving shape's base follows the terrain height at its position (at mid-sweep for a LiDAR
scan: its few centimetres of travel within a sweep do not change the ground under it).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from orchard_sim.config import ObstacleConfig
from orchard_sim.robot.scout import SCOUT, chassis_gaps_m
from orchard_sim.world.layout import Lane, Obstacle, OrchardLayout
from orchard_sim.world.terrain import Terrain


@dataclass(frozen=True)
class ObstacleKind:
    """Default shape, size and speed of a kind of obstacle."""

    shape: str
    size_m: tuple[float, float, float]
    speed_mps: float = 1.0
    yaw_deg: float = 0.0
    yield_m: float = 0.0


KINDS: dict[str, ObstacleKind] = {
    "bin": ObstacleKind("box", (1.2, 1.1, 0.75)),
    "branch": ObstacleKind("box", (2.0, 0.35, 0.35), yaw_deg=90.0),
    "trailer": ObstacleKind("box", (3.0, 1.6, 1.1)),
    "ladder": ObstacleKind("box", (1.2, 0.6, 2.4)),
    "person": ObstacleKind("capsule", (0.45, 0.45, 1.75), speed_mps=1.2, yield_m=1.0),
    "vehicle": ObstacleKind("box", (2.6, 1.4, 1.6), speed_mps=1.5, yield_m=3.0),
    "box": ObstacleKind("box", (0.5, 0.5, 1.0)),
    "cylinder": ObstacleKind("cylinder", (0.3, 0.3, 1.0)),
}

HIDDEN_Z_M = -50.0
"""Where a removed obstacle's mocap body is put (under the ground, out of every contact)."""

MOVER_PREFIX = "mover"
"""Mocap bodies and their geoms are named ``mover_<n>``."""


def alley_point(lane: Lane, along_m: float, offset_m: float) -> tuple[np.ndarray, float]:
    """World x, y and heading ``along_m`` along a lane and ``offset_m`` to its left.

    Beyond the lane's ends the point goes on straight along the end's heading (into the
    headland), so a path can lead out of the alley.
    """
    arc = lane.arc_length_m
    end = float(arc[-1])
    inside = float(np.clip(along_m, 0.0, end))
    x = np.interp(inside, arc, lane.points_xy_m[:, 0])
    y = np.interp(inside, arc, lane.points_xy_m[:, 1])
    heading = float(np.interp(inside, arc, lane.heading_rad))
    beyond = along_m - inside
    forward = np.array([np.cos(heading), np.sin(heading)])
    left = np.array([-np.sin(heading), np.cos(heading)])
    return np.array([x, y]) + beyond * forward + offset_m * left, heading


class PathClock:
    """A mover's path time: the simulation time less the time it has waited so far.

    Piecewise linear in the simulation time (slope 1 walking, 0 waiting), kept as the
    breakpoints where the slope changed, so where a mover was at any past time is exact.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """No waiting yet: path time = simulation time."""
        self._sim_s = np.array([0.0])
        self._path_s = np.array([0.0])
        self._rate = 1.0

    def path_time_s(self, time_s: np.ndarray) -> np.ndarray:
        """Path time at each simulation time (after the last change: at the current rate)."""
        out = np.interp(time_s, self._sim_s, self._path_s)
        last = self._sim_s[-1]
        beyond = time_s > last
        if np.any(beyond):
            out[beyond] = self._path_s[-1] + self._rate * (time_s[beyond] - last)
        before = time_s < self._sim_s[0]
        out[before] = time_s[before]
        return out

    def set_waiting(self, time_s: float, waiting: bool) -> None:
        """From ``time_s`` on, wait (path time stands) or walk."""
        rate = 0.0 if waiting else 1.0
        if rate == self._rate:
            return
        now = float(self.path_time_s(np.array([time_s]))[0])
        self._sim_s = np.append(self._sim_s, time_s)
        self._path_s = np.append(self._path_s, now)
        self._rate = rate


@dataclass(frozen=True, eq=False)
class MovingObstacle:
    """A kinematic obstacle: where it is at any time, from its timed path.

    Attributes:
        kind: What it is.
        shape: ``box`` or ``capsule`` (vertical).
        size_m: (3,) length, width, height (capsule: diameter, -, height).
        knot_time_s: (K,) times of the path's knots (pauses are two knots at one place).
        knot_xy_m: (K, 2) where it is at each knot; it stands at the first before and at the
            last after.
        interval_yaw_rad: (K + 1,) heading before the first knot, between knots, after the last.
        remove_s: When it is taken away (inf: never).
        element: Its label in the LiDAR's hits (after the static obstacles).
        yield_m: It waits while the robot is within this distance ahead on its path.
        clock: Its path time (knot times are path times), which stands while it waits.
    """

    kind: str
    shape: str
    size_m: np.ndarray
    knot_time_s: np.ndarray
    knot_xy_m: np.ndarray
    interval_yaw_rad: np.ndarray
    remove_s: float
    element: int
    yield_m: float = 0.0
    clock: PathClock = dataclasses.field(default_factory=PathClock)

    @property
    def half_width_m(self) -> float:
        """Half its width across its heading (a capsule's radius)."""
        return 0.5 * float(self.size_m[0] if self.shape == "capsule" else self.size_m[1])

    @functools.cached_property
    def bound_radius_m(self) -> float:
        """Radius of a sphere about its centre that holds it."""
        return 0.5 * float(np.linalg.norm(self.size_m))

    @functools.cached_property
    def max_speed_mps(self) -> float:
        """Its fastest speed along its path."""
        dt = np.diff(self.knot_time_s)
        moving = dt > 0.0
        if not moving.any():
            return 0.0
        step = np.linalg.norm(np.diff(self.knot_xy_m, axis=0), axis=1)
        return float(np.max(step[moving] / dt[moving]))

    def xy_yaw_at(self, time_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Position (N, 2) and heading (N,) at each simulation time."""
        t = self.clock.path_time_s(np.atleast_1d(np.asarray(time_s, dtype=float)))
        xy = np.empty((len(t), 2))
        xy[:, 0] = np.interp(t, self.knot_time_s, self.knot_xy_m[:, 0])
        xy[:, 1] = np.interp(t, self.knot_time_s, self.knot_xy_m[:, 1])
        yaw = self.interval_yaw_rad[np.searchsorted(self.knot_time_s, t, side="right")]
        return xy, yaw

    def heading_now(self, time_s: float) -> np.ndarray | None:
        """Unit direction it walks at ``time_s`` had it not been waiting; None if standing."""
        t = float(self.clock.path_time_s(np.array([time_s]))[0])
        k = int(np.searchsorted(self.knot_time_s, t, side="right"))
        if k == 0 or k >= len(self.knot_time_s):
            return None
        step = self.knot_xy_m[k] - self.knot_xy_m[k - 1]
        length = float(np.linalg.norm(step))
        return step / length if length > 1e-9 else None

    def present_at(self, time_s: np.ndarray | float) -> np.ndarray:
        """Whether it is in the world at each time (not yet removed)."""
        return np.atleast_1d(np.asarray(time_s, dtype=float)) < self.remove_s


def _timed_path(
    start_xy: np.ndarray,
    start_yaw: float,
    waypoints_xy: list[np.ndarray],
    speed_mps: float,
    start_s: float,
    pause_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Knot times, knot positions and interval headings of a walk through ``waypoints_xy``."""
    times, points, yaws = [start_s], [start_xy], [start_yaw]
    for k, target in enumerate(waypoints_xy):
        step = target - points[-1]
        length = float(np.linalg.norm(step))
        if length < 1e-9:
            continue
        yaw = float(np.arctan2(step[1], step[0]))
        times.append(times[-1] + length / speed_mps)
        points.append(target)
        yaws.append(yaw)  # the interval just walked
        if pause_s > 0.0 and k < len(waypoints_xy) - 1:
            times.append(times[-1] + pause_s)
            points.append(target)
            yaws.append(yaw)
    # Headings: before the first knot it faces its first leg; after the last, its last.
    first = yaws[1] if len(yaws) > 1 else start_yaw
    interval = np.array([first, *yaws[1:], yaws[-1]])
    return np.array(times), np.array(points), interval


def place_obstacles(
    layout: OrchardLayout, obstacles: tuple[ObstacleConfig, ...]
) -> tuple[OrchardLayout, ObstacleCourse]:
    """The layout with today's static obstacles, and the course of the moving ones.

    Raises:
        ValueError: If an obstacle names an alley the orchard does not have.
    """
    static: list[Obstacle] = list(layout.obstacles)
    movers: list[tuple[ObstacleConfig, ObstacleKind]] = []
    spacing = layout.config.tree_spacing_m
    for spec in obstacles:
        if spec.alley >= len(layout.lanes):
            raise ValueError(
                f"obstacle in alley {spec.alley}, but there are {len(layout.lanes)} alleys"
            )
        kind = KINDS[spec.kind]
        if spec.path or spec.remove_s is not None:
            movers.append((spec, kind))
            continue
        lane = layout.lanes[spec.alley]
        # along_m counts from the first tree, half a tree gap after the lane's start.
        xy, heading = alley_point(lane, spec.along_m + 0.5 * spacing, spec.offset_m)
        size = np.array(spec.size_m or kind.size_m, dtype=float)
        yaw = heading + np.radians(kind.yaw_deg if spec.yaw_deg is None else spec.yaw_deg)
        z = float(layout.terrain.height_at(xy)) + 0.5 * size[2]
        static.append(Obstacle(spec.kind, kind.shape, np.array([*xy, z]), size, float(yaw)))
    moving: list[MovingObstacle] = []
    for spec, kind in movers:
        lane = layout.lanes[spec.alley]
        xy, heading = alley_point(lane, spec.along_m + 0.5 * spacing, spec.offset_m)
        waypoints = [alley_point(lane, w.along_m + 0.5 * spacing, w.offset_m)[0] for w in spec.path]
        yaw0 = heading + np.radians(kind.yaw_deg if spec.yaw_deg is None else spec.yaw_deg)
        speed = spec.speed_mps or kind.speed_mps
        times, points, yaws = _timed_path(xy, yaw0, waypoints, speed, spec.start_s, spec.pause_s)
        if spec.yaw_deg is not None and spec.path:
            yaws = yaws + np.radians(spec.yaw_deg)
        moving.append(
            MovingObstacle(
                spec.kind,
                kind.shape,
                np.array(spec.size_m or kind.size_m, dtype=float),
                times,
                points,
                yaws,
                np.inf if spec.remove_s is None else float(spec.remove_s),
                len(static) + len(moving),
                kind.yield_m if spec.yield_m is None else float(spec.yield_m),
            )
        )
    placed = dataclasses.replace(layout, obstacles=tuple(static))
    return placed, ObstacleCourse(tuple(moving), layout.terrain)


class ObstacleCourse:
    """The moving obstacles of a run: their bodies in the physics and their ray casting.

    Args:
        movers: The kinematic obstacles.
        terrain: The ground they stand on.
    """

    def __init__(self, movers: tuple[MovingObstacle, ...], terrain: Terrain) -> None:
        self.movers = movers
        self.terrain = terrain
        self._mocap: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.movers)

    def add_to_spec(self, spec: mujoco.MjSpec, rgba: tuple[float, float, float, float]) -> None:
        """One mocap body per mover (named ``mover_<n>``), its geom colliding with the robot."""
        for n, mover in enumerate(self.movers):
            xy, _ = mover.xy_yaw_at(0.0)
            body = spec.worldbody.add_body(
                name=f"{MOVER_PREFIX}_{n}", mocap=True, pos=[*xy[0], HIDDEN_Z_M]
            )
            length, width, height = mover.size_m
            if mover.shape == "capsule":
                radius = 0.5 * length
                body.add_geom(
                    name=f"{MOVER_PREFIX}_{n}",
                    type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                    size=[radius, max(0.5 * height - radius, 1e-3), 0.0],
                    pos=[0.0, 0.0, 0.5 * height],
                    rgba=(0.20, 0.30, 0.75, 1.0),
                    contype=1,
                    conaffinity=1,
                    condim=3,
                    group=5,
                )
            else:
                body.add_geom(
                    name=f"{MOVER_PREFIX}_{n}",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.5 * length, 0.5 * width, 0.5 * height],
                    pos=[0.0, 0.0, 0.5 * height],
                    rgba=rgba,
                    contype=1,
                    conaffinity=1,
                    condim=3,
                    group=5,
                )

    def bind(self, model: mujoco.MjModel) -> None:
        """Find the movers' mocap slots in a compiled model."""
        self._mocap = np.array(
            [model.body_mocapid[model.body(f"{MOVER_PREFIX}_{n}").id] for n in range(len(self))],
            dtype=int,
        )

    @property
    def yields(self) -> bool:
        """Whether any mover waits for the robot (it needs the robot's pose each step)."""
        return any(m.yield_m > 0.0 for m in self.movers)

    def reset(self) -> None:
        """Every mover at the start of its path, no waiting yet."""
        for mover in self.movers:
            mover.clock.reset()

    def give_way(self, time_s: float, robot_xy_m: np.ndarray, robot_yaw_rad: float) -> None:
        """Let each yielding mover wait while the robot's chassis is in its way, or walk on.

        Args:
            time_s: Now.
            robot_xy_m: The robot's true position (2,).
            robot_yaw_rad: Its true heading (the chassis is the Scout's rectangle).
        """
        for mover in self.movers:
            if mover.yield_m <= 0.0:
                continue
            walking = mover.heading_now(time_s)
            blocked = False
            if walking is not None and bool(mover.present_at(time_s)[0]):
                xy, _ = mover.xy_yaw_at(time_s)
                ahead = np.linspace(0.0, mover.yield_m, max(2, int(mover.yield_m / 0.1) + 1))
                offsets = xy[0] + ahead[:, None] * walking - robot_xy_m
                gap = chassis_gaps_m(offsets, robot_yaw_rad, SCOUT.length_m, SCOUT.width_m)
                blocked = float(gap.min()) < mover.half_width_m  # its body within yield_m
            mover.clock.set_waiting(time_s, blocked)

    def place(self, data: mujoco.MjData, time_s: float) -> None:
        """Put every mover's body where its path has it at ``time_s``."""
        if self._mocap is None or len(self._mocap) == 0:
            return
        for mover, slot in zip(self.movers, self._mocap, strict=True):
            xy, yaw = mover.xy_yaw_at(time_s)
            present = bool(mover.present_at(time_s)[0])
            z = float(self.terrain.height_at(xy)[0]) if present else HIDDEN_Z_M
            data.mocap_pos[slot] = (xy[0, 0], xy[0, 1], z)
            data.mocap_quat[slot] = (np.cos(0.5 * yaw[0]), 0.0, 0.0, np.sin(0.5 * yaw[0]))

    def cast(
        self,
        origins_m: np.ndarray,
        directions: np.ndarray,
        time_s: np.ndarray,
        max_range_m: float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The nearest mover each ray meets, each where it is at that ray's time.

        Args:
            origins_m: (N, 3) ray origins, world ENU.
            directions: (N, 3) unit directions.
            time_s: (N,) when each ray is cast.
            max_range_m: Nothing beyond this is hit.

        Returns:
            Distance (N,) (inf where none), the mover's index (N,) (-1 where none) and the
            surface normal at the hit (N, 3).
        """
        n = len(origins_m)
        distance = np.full(n, np.inf)
        which = np.full(n, -1, dtype=np.int64)
        normal = np.zeros((n, 3))
        if n == 0:
            return distance, which, normal
        # Kept in their own precision (float32 from the LiDAR) for the cone test over every
        # ray; the candidates are taken to float64 for the exact test.
        origins = np.asarray(origins_m)
        dirs = np.asarray(directions)
        times = np.asarray(time_s, dtype=float)
        t_mid = 0.5 * (float(times.min()) + float(times.max()))
        span_s = float(times.max()) - float(times.min())
        # A cone per mover from the rays' central origin that holds it over the whole cast (its
        # bounding sphere, grown by its travel and by how far the origins spread): one small
        # matrix product picks the candidate rays for all movers at once.
        # The origins' bounding box: its centre, and half its diagonal holds every origin.
        # Column by column: NumPy's axis-0 reduction over an (N, 3) array is ~20x slower.
        low = np.array([float(origins[:, k].min()) for k in range(3)])
        high = np.array([float(origins[:, k].max()) for k in range(3)])
        origin = 0.5 * (low + high)
        spread = 0.5 * float(np.linalg.norm(high - low)) + 1e-4
        centres, reaches = [], []
        for mover in self.movers:
            xy_mid, _ = mover.xy_yaw_at(t_mid)
            ground = float(self.terrain.height_at(xy_mid)[0])
            centres.append([xy_mid[0, 0], xy_mid[0, 1], ground + 0.5 * mover.size_m[2]])
            reaches.append(
                mover.bound_radius_m + mover.max_speed_mps * 0.5 * span_s + spread + 1e-3
            )
        offset = np.array(centres) - origin
        distance_to = np.linalg.norm(offset, axis=1)
        cos_cone = np.sqrt(
            np.clip(1.0 - (np.array(reaches) / np.maximum(distance_to, 1e-9)) ** 2, 0.0, 1.0)
        )
        cos_cone[distance_to <= np.array(reaches)] = -1.0  # the origin is inside: every ray
        towards = offset / np.maximum(distance_to, 1e-9)[:, None]
        cosine = dirs @ towards.T.astype(dirs.dtype)  # (N, movers)
        cos_cone -= 1e-5  # float32 rounding of the directions
        for index, mover in enumerate(self.movers):
            if distance_to[index] - reaches[index] > max_range_m:
                continue
            ground = centres[index][2] - 0.5 * mover.size_m[2]
            near = np.flatnonzero(cosine[:, index] >= cos_cone[index])
            near = near[mover.present_at(times[near])]
            if len(near) == 0:
                continue
            xy, yaw = mover.xy_yaw_at(times[near])
            base = np.column_stack([xy, np.full(len(near), ground)])
            o_near = origins[near].astype(float)
            d_near = dirs[near].astype(float)
            if mover.shape == "capsule":
                t, nrm = _ray_capsule(o_near, d_near, base, mover.size_m)
            else:
                t, nrm = _ray_box(o_near, d_near, base, yaw, mover.size_m)
            closer = (t < distance[near]) & (t <= max_range_m)
            rays = near[closer]
            distance[rays] = t[closer]
            which[rays] = index
            normal[rays] = nrm[closer]
        return distance, which, normal


def _ray_capsule(
    origins: np.ndarray, dirs: np.ndarray, base: np.ndarray, size_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (inf for a miss) and outward normal where rays meet vertical capsules.

    Each capsule stands on ``base`` (N, 3): radius ``size_m[0] / 2``, total height
    ``size_m[2]``.
    """
    radius = 0.5 * float(size_m[0])
    z_low = base[:, 2] + radius
    z_high = base[:, 2] + max(float(size_m[2]) - radius, radius)
    rel = origins - base
    best = np.full(len(origins), np.inf)
    normal = np.zeros_like(origins)
    # The side: the infinite vertical cylinder, between the two sphere centres.
    a = dirs[:, 0] ** 2 + dirs[:, 1] ** 2
    b = 2.0 * (rel[:, 0] * dirs[:, 0] + rel[:, 1] * dirs[:, 1])
    c = rel[:, 0] ** 2 + rel[:, 1] ** 2 - radius * radius
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    z_hit = origins[:, 2] + t_side * dirs[:, 2]
    side = (disc >= 0.0) & (a > 1e-12) & (t_side > 0.0) & (z_hit >= z_low) & (z_hit <= z_high)
    best[side] = t_side[side]
    hit_xy = rel[side, :2] + t_side[side, None] * dirs[side, :2]
    normal[side, :2] = hit_xy / radius
    # The caps: spheres at both ends, taken where they are nearer.
    for z_centre, below in ((z_low, True), (z_high, False)):
        to = origins - np.column_stack([base[:, :2], z_centre])
        half_b = np.einsum("ij,ij->i", to, dirs)
        cc = np.einsum("ij,ij->i", to, to) - radius * radius
        d = half_b * half_b - cc
        t_cap = -half_b - np.sqrt(np.maximum(d, 0.0))
        z_cap = origins[:, 2] + t_cap * dirs[:, 2]
        on_cap = (z_cap <= z_centre) if below else (z_cap >= z_centre)
        cap = (d >= 0.0) & (t_cap > 0.0) & on_cap & (t_cap < best)
        best[cap] = t_cap[cap]
        normal[cap] = (to[cap] + t_cap[cap, None] * dirs[cap]) / radius
    return best, normal


def _ray_box(
    origins: np.ndarray,
    dirs: np.ndarray,
    base: np.ndarray,
    yaw_rad: np.ndarray,
    size_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance (inf for a miss) and outward normal where rays meet boxes turned by ``yaw_rad``.

    Each box stands on ``base`` (N, 3) with its length along ``yaw_rad`` (the slab method in
    the box's frame).
    """
    half = 0.5 * np.asarray(size_m, dtype=float)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    rel = origins - base
    rel[:, 2] -= half[2]
    local_o = np.column_stack(
        [c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]]
    )
    local_d = np.column_stack(
        [c * dirs[:, 0] + s * dirs[:, 1], -s * dirs[:, 0] + c * dirs[:, 1], dirs[:, 2]]
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / local_d
        t1 = (-half - local_o) * inverse
        t2 = (half - local_o) * inverse
    t_low = np.fmin(t1, t2)
    t_high = np.fmax(t1, t2)
    t_near = np.max(t_low, axis=1)
    t_far = np.min(t_high, axis=1)
    hit = (t_near <= t_far) & (t_near > 0.0) & np.isfinite(t_near)
    distance = np.where(hit, t_near, np.inf)
    axis = np.argmax(t_low, axis=1)
    local_n = np.zeros_like(origins)
    rows = np.arange(len(origins))
    local_n[rows, axis] = -np.sign(local_d[rows, axis])
    normal = np.column_stack(
        [
            c * local_n[:, 0] - s * local_n[:, 1],
            s * local_n[:, 0] + c * local_n[:, 1],
            local_n[:, 2],
        ]
    )
    normal[~hit] = 0.0
    return distance, normal
