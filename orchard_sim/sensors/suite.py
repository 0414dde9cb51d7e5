"""The robot's sensors for a scenario, wired to the scheduler, with a log of what they gave."""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from nav_stack.messages import CameraFrame, Extrinsics, LidarScan
from orchard_sim.config import Scenario
from orchard_sim.robot.scout import ROBOT_PREFIX
from orchard_sim.seeding import robot_rng, sensor_rng
from orchard_sim.sensors.base import Sensor, SensorContext
from orchard_sim.sensors.calibration import RobotCalibration, robot_calibration, robot_serial
from orchard_sim.sensors.camera import Camera
from orchard_sim.sensors.faults import SensorFaults
from orchard_sim.sensors.gnss import Gnss
from orchard_sim.sensors.imu import Imu
from orchard_sim.sensors.lidar import PRESETS, Lidar
from orchard_sim.sensors.raycast import SceneRaycaster
from orchard_sim.sensors.wheel_odometry import WheelEncoders
from orchard_sim.sim.scheduler import Later, Scheduler, settled
from orchard_sim.world.layout import OrchardLayout
from orchard_sim.world.magnetics import SteelPostField
from orchard_sim.world.mesh import static_mesh
from orchard_sim.world.obstacles import ObstacleCourse
from orchard_sim.world.wind import CanopySway

_NO_PIXELS = np.zeros((0, 0, 3), np.uint8)
_NO_POINTS = np.zeros((0, 3), np.float32)
_NONE = np.zeros(0, np.float32)


def _without_points(scan: LidarScan) -> LidarScan:
    """The scan's stamp, duration and extrinsics, without its returns."""
    return dataclasses.replace(
        scan,
        points_m=_NO_POINTS,
        range_m=_NONE,
        ring=_NONE.astype(np.uint8),
        azimuth_rad=_NONE,
        time_offset_s=_NONE,
        intensity=None,
    )


def _loggable(reading: Any) -> Any:
    """What the log keeps of a reading: all of it, but a camera frame's pixels."""
    if isinstance(reading, CameraFrame) and reading.image_rgb.size:
        return dataclasses.replace(reading, image_rgb=_NO_PIXELS)
    return reading


def site_extrinsics(model: mujoco.MjModel, site_name: str) -> Extrinsics:
    """The true pose of a robot site in base_link (the world side of a mount)."""
    site = model.site(f"{ROBOT_PREFIX}{site_name}")
    return Extrinsics(site.pos.copy(), site.quat.copy())


def grass(scenario: Scenario) -> tuple[float, float]:
    """Height of the alleys' grass today and a return's mean depth in it (0, 0 without).

    The mapping day's grass (``realism.ground``), grown by ``realism.orchard_changes`` on a
    run's day (a mapping drive's scenario has the changes off).
    """
    ground = scenario.realism.active("ground")
    if ground is None:
        return 0.0, 0.0
    changes = scenario.realism.active("orchard_changes")
    growth = 0.0 if changes is None else changes.grass_growth_m
    return max(ground.grass_height_m + growth, 0.0), ground.grass_penetration_m


@dataclass
class SensorLog:
    """Every reading each sensor produced, with its truth side channel (for scoring)."""

    readings: dict[str, list[Any]] = field(default_factory=lambda: defaultdict(list))
    truth: dict[str, list[Any]] = field(default_factory=lambda: defaultdict(list))
    lidar_returns: list[int] = field(default_factory=list)
    """Returns in each LiDAR sweep (kept when the scans' points are not)."""


class SensorSuite:
    """Builds the enabled sensors of a scenario and schedules them.

    Args:
        scenario: The scenario (its ``sensors`` section, canopy porosity, seed).
        model: The compiled orchard model.
        data: Its data (shared with the simulation).
        layout: The orchard (for the ray-casting mesh and the camera's tags).
        raycaster: A prebuilt ray caster for this layout (built here when None).
        course: Today's moving obstacles, for the ray caster built here.
        camera_scene: What the camera renders when it is not ``model`` and ``data``: a tiled
            orchard's whole-block model and its own data.
        keep_lidar_points: Keep every scan's returns (and their labels) in the log; without,
            the log keeps each scan's stamp, extrinsics and number of returns (a 20-minute
            run's scans are 12 GB).
    """

    def __init__(
        self,
        scenario: Scenario,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        layout: OrchardLayout,
        raycaster: SceneRaycaster | None = None,
        course: ObstacleCourse | None = None,
        camera_scene: tuple[mujoco.MjModel, mujoco.MjData] | None = None,
        keep_lidar_points: bool = True,
    ) -> None:
        cfg = scenario.sensors
        realism = scenario.realism
        self.scenario = scenario
        self.calibration: RobotCalibration = robot_calibration(scenario)
        self.stamps_in_whole_ns = scenario.sim.stamps_in_whole_ns
        serial = robot_serial(scenario)
        self.context = SensorContext(model, data, scenario.sim.physics_step_s)
        needs_rays = cfg.lidar.enabled or cfg.gnss.enabled
        self._owns_raycaster = raycaster is None and needs_rays
        if raycaster is None and needs_rays:
            raycaster = SceneRaycaster(
                static_mesh(layout),
                course,
                max_rays=max(PRESETS[cfg.lidar.preset].n_lasers * cfg.lidar.columns, 1024),
            )
        self.raycaster = raycaster
        self.sensors: list[Sensor] = []
        canopy = scenario.orchard.canopy
        wind = realism.active("wind")
        if cfg.lidar.enabled:
            assert raycaster is not None
            believed = self.calibration.believed("lidar", site_extrinsics(model, "lidar"))
            self.sensors.append(
                Lidar(
                    cfg.lidar,
                    canopy,
                    raycaster,
                    believed,
                    realism.active("lidar"),
                    serial,
                    None if wind is None else CanopySway(wind),
                    (
                        layout.wires.start_xyz_m,
                        layout.wires.end_xyz_m,
                        layout.config.trellis.wire_radius_m,
                    ),
                    *grass(scenario),
                )
            )
        if cfg.imu.enabled:
            imu_field = realism.active("imu")
            posts = None
            if imu_field is not None and imu_field.post_axial_moment_am2 > 0.0:
                posts = SteelPostField(
                    layout.post_base_xyz_m,
                    scenario.orchard.trellis.top_height_m,
                    imu_field.post_embedment_m,
                    imu_field.post_axial_moment_am2,
                    np.asarray(cfg.imu.magnetic_field_enu_t),
                )
            self.sensors.append(Imu(cfg.imu, imu_field, serial, posts))
        if cfg.gnss.enabled:
            assert raycaster is not None
            self.sensors.append(Gnss(cfg.gnss, canopy, raycaster, realism.active("gnss")))
        if cfg.wheel_odometry.enabled:
            wheels = realism.active("wheels")
            self.sensors.append(
                WheelEncoders.for_model(
                    cfg.wheel_odometry,
                    model,
                    self.calibration.wheel_radius_m,
                    0.0 if wheels is None else wheels.missed_count_probability,
                )
            )
        if cfg.camera.enabled:
            scene_model, scene_data = (model, data) if camera_scene is None else camera_scene
            camera = Camera(
                cfg.camera, scene_model, scene_data, layout, realism.active("camera"), serial
            )
            camera.extrinsics = self.calibration.believed("camera", camera.extrinsics)
            self.sensors.append(camera)
        self.day = realism.day
        # Clock errors: a fixed offset per sensor (the robot's drivers), jitter per message.
        clocks = realism.active("clocks")
        self._clock_offset_s: dict[str, float] = {}
        self._clock_jitter_s: dict[str, float] = {}
        if clocks is not None:
            rng = robot_rng(serial, "clock offsets")
            for sensor in self.sensors:
                error = getattr(clocks, sensor.name)
                self._clock_offset_s[sensor.name] = abs(error.offset_sd_s * rng.normal())
                self._clock_jitter_s[sensor.name] = error.jitter_sd_s
        self.faults = SensorFaults(scenario.faults)
        self.rngs = self._streams(scenario.seed)
        self.log = SensorLog()
        self.keep_lidar_points = keep_lidar_points
        self._truth_of: dict[int, Any] = {}
        self._unsettled: list[tuple[list[Any], int]] = []

    def mounts(self) -> dict[str, tuple[Extrinsics, Extrinsics]]:
        """Each enabled sensor's mount as the robot believes it and as it is: (belief, truth).

        Keys ``lidar``, ``imu``, ``gnss_antenna``, ``camera`` (its optical frame: OpenCV's
        x right, y down, z forward); wheel encoders have no mount.
        """
        model = self.context.model
        out: dict[str, tuple[Extrinsics, Extrinsics]] = {}
        for sensor in self.sensors:
            if isinstance(sensor, Camera):
                out["camera"] = (sensor.extrinsics, sensor.true_extrinsics)
                continue
            site = {"lidar": "lidar", "imu": "imu", "gnss": "gnss_antenna"}.get(sensor.name)
            if site is not None:
                truth = site_extrinsics(model, site)
                out[site] = (self.calibration.believed(site, truth), truth)
        return out

    def attach(self, scheduler: Scheduler) -> None:
        """Register every sensor with the scheduler."""
        for sensor in self.sensors:
            scheduler.add(
                sensor.name,
                sensor.rate_hz,
                self._sampler(sensor),
                sensor.latency_s,
                begin=self._beginner(sensor) if hasattr(sensor, "begin") else None,
            )

    def _streams(self, seed: int) -> dict[str, np.random.Generator]:
        streams = {s.name: sensor_rng(seed, s.name, self.day) for s in self.sensors}
        for name in self._clock_offset_s:
            streams[f"{name} clock"] = sensor_rng(seed, f"{name} clock", self.day)
        return streams

    def _sampler(self, sensor: Sensor) -> Callable[[float], Any]:
        name = sensor.name

        measure = getattr(sensor, "measure_later", sensor.measure)
        whole_ns = self.stamps_in_whole_ns

        faults = self.faults

        def sample(stamp_s: float) -> Any:
            self.context.stamp_s = stamp_s
            faults.before(sensor, stamp_s)
            reading = measure(self.context, self.rngs[name])
            if reading is None:
                return None
            reading, truth = faults.after(name, stamp_s, reading, sensor.truth())
            offset_s = jitter_s = 0.0
            if name in self._clock_offset_s:
                # The driver stamps late by its offset and jitter: the stamp says earlier than
                # the instant measured, never later than the reading's delivery.
                offset_s = self._clock_offset_s[name]
                jitter_s = abs(self._clock_jitter_s[name] * self.rngs[f"{name} clock"].normal())
            if offset_s or jitter_s or whole_ns:

                def restamp(r: Any) -> Any:
                    stamp_s = r.stamp_s - offset_s - jitter_s
                    if whole_ns:
                        stamp_s = round(stamp_s * 1e9) / 1e9
                    return dataclasses.replace(r, stamp_s=stamp_s)

                reading = reading.then(restamp) if isinstance(reading, Later) else restamp(reading)
            # Truth travels beside the reading, keyed by identity, never inside it.
            self._truth_of[id(reading)] = truth
            return reading

        return sample

    def _beginner(self, sensor: Sensor) -> Callable[[float], None]:
        name = sensor.name

        def begin(stamp_s: float) -> None:
            self.context.stamp_s = stamp_s
            sensor.begin(self.context, self.rngs[name])  # type: ignore[attr-defined]

        return begin

    def reset(self, seed: int | None = None) -> None:
        """Power-on every sensor with its own generator (re-seeded: runs repeat exactly).

        Args:
            seed: Seed of the sensors' noise; the scenario's seed when None.
        """
        seed = self.scenario.seed if seed is None else seed
        self.rngs = self._streams(seed)
        for sensor in self.sensors:
            sensor.reset(self.rngs[sensor.name])
        self.context.reset(0.0)
        self.faults.reset()
        self.log = SensorLog()
        self._truth_of = {}
        self._unsettled = []

    def record(self, name: str, reading: Any) -> None:
        """Keep a delivered reading (or its :class:`Later`), and its truth, in the log.

        A :class:`Later` is put in place by :meth:`settle`, once its consumer has had it.
        Camera frames are logged without their pixels (``image_rgb`` of shape (0, 0, 3)): the
        consumers have the images at delivery, and a 10-minute run at 10 Hz would keep
        16 GB of them.
        """
        truth = self._truth_of.pop(id(reading), None)
        if isinstance(reading, LidarScan):
            self.log.lidar_returns.append(len(reading.range_m))
            if not self.keep_lidar_points:
                reading, truth = _without_points(reading), None
        self.log.truth[name].append(truth)
        readings = self.log.readings[name]
        if isinstance(reading, Later):
            self._unsettled.append((readings, len(readings)))
        readings.append(_loggable(reading))

    def settle(self) -> None:
        """Put the readings made since the last call in the log in place of their Laters."""
        for readings, k in self._unsettled:
            readings[k] = _loggable(settled(readings[k]))
        self._unsettled.clear()

    def close(self) -> None:
        """Release what the sensors hold (the camera's renderer, the caster's threads)."""
        for sensor in self.sensors:
            sensor.close()
        if self._owns_raycaster and self.raycaster is not None:
            self.raycaster.close()
