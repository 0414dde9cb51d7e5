"""``OrchardNav-v0``: follow the serpentine route through the orchard from sensor data.

- **Observation** (a ``Dict``, the parts chosen by ``observation``): ``lidar`` — the nearest
  return in each of ``lidar_bins`` azimuth sectors of the latest scan, all rings (metres,
  ``max_range`` where nothing returned); ``imu`` — the latest specific force and angular rate
  (6,); ``gnss`` — the latest fix in the map frame (east, north, up from the orchard's
  geodetic origin) and its quality (4,); ``route`` — ``route_points`` points of the planned
  route every 0.5 m ahead of the route point nearest the latest fix, map frame
  (``2 * route_points``), as a robot is given its map. No ground truth is in the
  observation (the reward and ``info`` use it).
- **Action**: a twist ``(v m/s, ω rad/s)``, clipped to the Scout's limits, held for
  ``action_period_s``; with ``normalize_actions=True`` the action space is ``[-1, 1]^2``, the
  limits' fractions (what most RL libraries expect).
- **Bounds**: every part has its physical range: the LiDAR's maximum range, the IMU's full
  scale (its spec sheet's setting, ``realism.imu``), the fix and the route within
  ``POSITION_MARGIN_M`` of the orchard's ground; an observation outside is clipped to it
  (a saturated sensor).
- **Reward**: metres of progress along the route, minus ``lateral_weight`` × the true lateral
  deviation (m) × the step's duration, minus ``collision_penalty`` per collision begun.
- **Termination**: a collision, or the end of the route; **truncation** at
  ``sim.max_duration_s``.
- ``reset(seed=...)`` re-seeds the sensors' noise (the orchard is the scenario's); the same
  seed gives the same episode. ``reset(options={"new_orchard": True})`` (or
  ``new_orchard_each_episode=True``) grows a new orchard first: the scenario's with a seed
  drawn from the episode's generator (so the same reset seed gives the same orchard); it
  costs a world build (``benchmarks/bench_env.py``). ``render_mode="rgb_array"`` renders a
  chase camera.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from nav_stack.geometry import geodetic_to_enu
from nav_stack.messages import FixQuality, GnssFix, ImuSample, LidarScan
from orchard_sim.config import Scenario, load_scenario
from orchard_sim.harness.nav_setup import build_nav_stack
from orchard_sim.harness.session import Session, start_pose
from orchard_sim.robot.drive import Twist
from orchard_sim.robot.scout import SCOUT
from orchard_sim.scoring.navigation import project_on_path
from orchard_sim.seeding import survey_rng, world_rng
from orchard_sim.sensors.imu import GRAVITY_MPS2
from orchard_sim.world import make_layout
from orchard_sim.world.layout import OrchardLayout

DEFAULT_SCENARIO = {
    "orchard": {"n_rows": 3, "trees_per_row": 8},
    "route": {"alleys": [0, 1]},
    "sim": {"max_duration_s": 120.0},
}
OBSERVATIONS = ("lidar", "imu", "gnss", "route")
POSITION_MARGIN_M = 200.0
"""Fixes and route points lie within this of the orchard's ground (a single-point fix errs
by metres, a multipath outlier by tens)."""
MAX_QUALITY = max(int(q) for q in FixQuality)


class OrchardNavEnv(gymnasium.Env):
    """The Scout on the scenario's route (see the module docstring).

    Args:
        scenario: A scenario, a path to one, or None for a 3 × 8 orchard.
        observation: Which parts the observation has.
        lidar_bins: Azimuth sectors of the LiDAR part.
        route_points: Route points in the ``route`` part (every 0.5 m ahead).
        action_period_s: Time an action is held (a multiple of the control period).
        lateral_weight: Reward per metre-second of lateral deviation (subtracted).
        collision_penalty: Reward per collision (subtracted).
        render_mode: None or ``rgb_array``.
        normalize_actions: Actions as fractions of the limits, in ``[-1, 1]``.
        new_orchard_each_episode: Every reset grows a new orchard (see the module docstring).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium's)

    def __init__(
        self,
        scenario: Scenario | str | None = None,
        observation: tuple[str, ...] = ("lidar", "imu", "gnss", "route"),
        lidar_bins: int = 180,
        route_points: int = 10,
        action_period_s: float = 0.1,
        lateral_weight: float = 1.0,
        collision_penalty: float = 10.0,
        render_mode: str | None = None,
        normalize_actions: bool = False,
        new_orchard_each_episode: bool = False,
    ) -> None:
        if isinstance(scenario, str):
            scenario = load_scenario(scenario)
        self.scenario = scenario or Scenario.model_validate(DEFAULT_SCENARIO)
        unknown = [o for o in observation if o not in OBSERVATIONS]
        if unknown or not observation:
            raise ValueError(f"observation = {observation!r}: parts must be in {OBSERVATIONS}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: must be None or 'rgb_array'")
        self.parts = tuple(observation)
        self.lidar_bins = lidar_bins
        self.route_points = route_points
        self.lateral_weight = lateral_weight
        self.collision_penalty = collision_penalty
        self.render_mode = render_mode
        self.normalize_actions = normalize_actions
        self.new_orchard_each_episode = new_orchard_each_episode
        self._action_period_s = action_period_s
        self._renderer: mujoco.Renderer | None = None
        self._camera = mujoco.MjvCamera()
        self.session: Session
        self.layout: OrchardLayout
        self.max_range_m: float
        self._build(self.scenario)

        limits = np.array(
            [SCOUT.top_speed_mps, self.scenario.robot.max_angular_rate_radps], dtype=np.float32
        )
        self._limits = limits
        unit = np.ones(2, dtype=np.float32)
        self.action_space = (
            spaces.Box(-unit, unit, dtype=np.float32)
            if normalize_actions
            else spaces.Box(-limits, limits, dtype=np.float32)
        )
        imu = self.scenario.realism.imu
        accel = imu.accel_full_scale_g * GRAVITY_MPS2
        gyro = np.radians(imu.gyro_full_scale_dps)
        # Positions: the orchard's ground, widened by the margin (fixed at construction, so a
        # new orchard each episode keeps the space: the scenario's size is the same).
        low_xy = self.layout.bounds_xy_m[0] - POSITION_MARGIN_M
        high_xy = self.layout.bounds_xy_m[1] + POSITION_MARGIN_M
        bounds: dict[str, tuple[np.ndarray, np.ndarray]] = {
            "lidar": (np.zeros(lidar_bins), np.full(lidar_bins, self.max_range_m)),
            "imu": (
                np.array([-accel] * 3 + [-gyro] * 3),
                np.array([accel] * 3 + [gyro] * 3),
            ),
            "gnss": (
                np.array([*low_xy, -POSITION_MARGIN_M, 0.0]),
                np.array([*high_xy, POSITION_MARGIN_M, float(MAX_QUALITY)]),
            ),
            "route": (np.tile(low_xy, route_points), np.tile(high_xy, route_points)),
        }
        self._bounds = {
            k: (lo.astype(np.float32), hi.astype(np.float32)) for k, (lo, hi) in bounds.items()
        }
        self.observation_space = spaces.Dict(
            {k: spaces.Box(*self._bounds[k], dtype=np.float32) for k in self.parts}
        )
        self._reset_state()

    def _build(self, scenario: Scenario) -> None:
        """The world, its sensors and the route of ``scenario`` (closing any earlier one)."""
        if hasattr(self, "session"):  # a new orchard: the old world goes
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None
            self.session.close()
        self.scenario = scenario
        self.layout = make_layout(scenario.orchard, world_rng(scenario.seed))
        self.session = Session(scenario, self.layout, start_pose(self.layout, scenario))
        nav = build_nav_stack(
            scenario, self.session.sim.model, self.layout, survey_rng(scenario.seed)
        )
        self.context = nav.context
        start = self.session.start_xy_yaw
        self.route = nav.planner.plan(nav.vector_map, start, nav.mission)
        period = self.session.sim.clock.control_period_s
        self.steps_per_action = max(1, round(self._action_period_s / period))
        self.max_range_m = float(scenario.sensors.lidar.max_range_m)

    def _reset_state(self) -> None:
        self._lidar = np.full(self.lidar_bins, self.max_range_m, dtype=np.float32)
        self._imu = np.zeros(6, dtype=np.float32)
        self._gnss = np.zeros(4, dtype=np.float32)
        self._progress_m = 0.0
        self._route_s_m = 0.0

    # -------------------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Back to the start; ``seed`` seeds the sensors' noise (and a new orchard's layout).

        ``options={"new_orchard": True}`` grows a new orchard first (see the module docstring).
        """
        super().reset(seed=seed)
        new_orchard = (options or {}).get("new_orchard", self.new_orchard_each_episode)
        if new_orchard:
            orchard_seed = int(self.np_random.integers(0, 2**31 - 1))
            self._build(self.scenario.model_copy(update={"seed": orchard_seed}))
        noise_seed = int(self.np_random.integers(0, 2**31 - 1))
        self.session.reset(noise_seed)
        self._reset_state()
        self._take(self.session.step(Twist(0.0, 0.0)))
        return self._observation(), self._info(0.0)

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Hold the twist for ``action_period_s``."""
        action = np.asarray(action, dtype=float)
        if self.normalize_actions:
            action = action * self._limits  # fractions of the limits, clipped below
        action = np.clip(action, -self._limits, self._limits)
        sim = self.session.sim
        before = sim.collisions
        for _ in range(self.steps_per_action):
            self._take(self.session.step(Twist(float(action[0]), float(action[1]))))
        dt = self.steps_per_action * sim.clock.control_period_s
        s, lateral = self._route_position(sim.state.position_m[:2])
        progress = s - self._progress_m
        self._progress_m = max(self._progress_m, s)
        new_collisions = sim.collisions - before
        reward = progress - self.lateral_weight * abs(lateral) * dt
        reward -= self.collision_penalty * new_collisions
        at_end = self.route.length_m - s < 0.3
        terminated = bool(new_collisions > 0 or at_end)
        truncated = bool(sim.clock.time_s >= self.scenario.sim.max_duration_s and not terminated)
        return self._observation(), float(reward), terminated, truncated, self._info(lateral)

    def render(self) -> np.ndarray | None:
        """A chase-camera image (``rgb_array``), or None without a render mode."""
        if self.render_mode != "rgb_array":
            return None
        model, data = self.session.view()  # the whole block, also when the physics is tiled
        if self._renderer is None:
            self._renderer = mujoco.Renderer(model, 240, 320)
        state = self.session.sim.state
        cam = self._camera
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = state.position_m
        cam.distance, cam.elevation = 6.0, -25.0
        cam.azimuth = np.degrees(state.yaw_rad)
        self._renderer.update_scene(data, camera=cam)
        return self._renderer.render().copy()

    def close(self) -> None:
        """Release the renderers."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.session.close()

    # -------------------------------------------------------------------------------------

    def _route_position(self, xy: np.ndarray) -> tuple[float, float]:
        s, lateral, _ = project_on_path(self.route, xy[None])
        return float(s[0]), float(lateral[0])

    def _take(self, deliveries: list[Any]) -> None:
        for delivery in deliveries:
            reading = delivery.reading
            if isinstance(reading, LidarScan) and "lidar" in self.parts:
                bins = np.full(self.lidar_bins, self.max_range_m, dtype=np.float32)
                sector = (
                    (np.mod(reading.azimuth_rad, 2 * np.pi) / (2 * np.pi) * self.lidar_bins)
                    .astype(int)
                    .clip(0, self.lidar_bins - 1)
                )
                np.minimum.at(bins, sector, reading.range_m.astype(np.float32))
                self._lidar = np.minimum(bins, self.max_range_m)
            elif isinstance(reading, ImuSample):
                self._imu = np.concatenate(
                    [reading.specific_force_mps2, reading.angular_velocity_radps]
                ).astype(np.float32)
            elif isinstance(reading, GnssFix) and reading.quality > 0:
                enu = geodetic_to_enu(
                    reading.latitude_deg,
                    reading.longitude_deg,
                    reading.height_m,
                    self.context.geodetic_origin,
                )
                self._gnss = np.array([*enu, float(reading.quality)], dtype=np.float32)
                # Where on the route the fix says the robot is (searching ahead only).
                ahead = self.route.arc_length_m >= self._route_s_m - 1.0
                d = np.linalg.norm(self.route.points_xy_m[ahead] - np.asarray(enu[:2]), axis=1)
                self._route_s_m = float(self.route.arc_length_m[ahead][np.argmin(d)])

    def _observation(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        if "lidar" in self.parts:
            out["lidar"] = self._lidar.copy()
        if "imu" in self.parts:
            out["imu"] = self._imu.copy()
        if "gnss" in self.parts:
            out["gnss"] = self._gnss.copy()
        if "route" in self.parts:
            ahead = self._route_s_m + 0.5 * np.arange(1, self.route_points + 1)
            pts = np.column_stack(
                [
                    np.interp(ahead, self.route.arc_length_m, self.route.points_xy_m[:, k])
                    for k in range(2)
                ]
            )
            out["route"] = pts.reshape(-1).astype(np.float32)
        # A reading beyond its range is what the sensor gives at full scale.
        return {k: np.clip(v, *self._bounds[k]) for k, v in out.items()}

    def _info(self, lateral_m: float) -> dict[str, Any]:
        sim = self.session.sim
        return {
            "time_s": sim.clock.time_s,
            "progress_m": self._progress_m,
            "lateral_m": lateral_m,
            "collisions": sim.collisions,
            "route_length_m": self.route.length_m,
        }
