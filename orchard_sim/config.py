"""Scenario schema: one strict pydantic model per section, units in every field name.

A scenario file is YAML. Every section has realistic defaults taken from the reference
Y-trellis pear orchard (rows 6.0 m apart, trees 3.0 m apart in the row, ~3 m tall), so a
scenario names only what it changes::

    name: demo
    seed: 0
    orchard:
      n_rows: 3
      trees_per_row: 12
    robot:
      speed_mps: 1.0

Errors are raised as :class:`ScenarioError` whose message is one line naming the file, the
field (as a dotted path), the offending value and what is allowed.
"""

from __future__ import annotations

import math
import types
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Union, get_args, get_origin

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from nav_stack import registry
from nav_stack.planning import check_turns
from orchard_sim.sim.clock import steps_per_period

PositiveFloat = Annotated[float, Field(gt=0.0)]
NonNegativeFloat = Annotated[float, Field(ge=0.0)]
Probability = Annotated[float, Field(ge=0.0, le=1.0)]


class ScenarioError(ValueError):
    """A scenario file (or an override) that cannot be used; the message is one line."""


def _loose(value: Any, annotation: Any) -> str | None:
    """Why ``value`` is no ``annotation`` by the schema's strict rules, or None if it is one.

    Pydantic's lax mode would take ``"1.0"`` or ``true`` for a number and ``"yes"`` or ``1``
    for a boolean; a scenario must say what it means. Containers are checked element by
    element; nested sections check themselves.
    """
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is Annotated:
        return _loose(value, args[0])
    if origin in (Union, types.UnionType):
        reasons = [_loose(value, arg) for arg in args if arg is not type(None)]
        return None if value is None or None in reasons else reasons[0]
    if annotation is bool:
        return None if isinstance(value, bool) else "must be true or false"
    if annotation in (float, int):
        if isinstance(value, bool):
            return "must be a number, not true or false"
        if isinstance(value, str):
            return "must be a number, not a string"
        return None
    if origin in (tuple, list) and isinstance(value, (list, tuple)):
        items = args[:1] * len(value) if len(args) != len(value) or Ellipsis in args else args
        for item, arg in zip(value, items, strict=False):
            if arg is not Ellipsis and (reason := _loose(item, arg)) is not None:
                return reason
    return None


class _Section(BaseModel):
    """Base for every section: unknown fields are errors, values are immutable.

    Numbers and booleans must be given as such (no ``"1.0"`` for 1.0, no ``true`` for 1).
    Validators run on defaults too (``validate_default``), so a rule between two fields holds
    when only one of them is given (``lidar.columns: 1801`` against the default pose groups).
    """

    model_config = ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False, validate_default=True
    )

    @model_validator(mode="before")
    @classmethod
    def _strict_scalars(cls, data: Any) -> Any:
        if isinstance(data, dict):
            for name, value in data.items():
                field = cls.model_fields.get(name) if isinstance(name, str) else None
                if field is not None and (reason := _loose(value, field.annotation)) is not None:
                    raise PydanticCustomError(
                        "loose_scalar", reason, {"field": name, "value": value}
                    )
        return data


class TreeConfig(_Section):
    """Geometry of a Y-trained pear tree: a trunk that forks into two leaders."""

    height_m: PositiveFloat = Field(3.0, description="Mean tree height (top of the leaders).")
    height_sd_m: NonNegativeFloat = Field(0.15, description="Tree-to-tree SD of the height.")
    trunk_height_m: PositiveFloat = Field(0.6, description="Height of the fork (crotch).")
    trunk_radius_m: PositiveFloat = Field(0.07, description="Trunk radius at the base.")
    leader_radius_m: PositiveFloat = Field(0.035, description="Radius of each leader.")
    leader_angle_sd_deg: NonNegativeFloat = Field(
        2.0, description="Tree-to-tree SD of each leader's angle around the trellis arm angle."
    )

    @field_validator("trunk_height_m")
    @classmethod
    def _fork_below_top(cls, value: float, info: Any) -> float:
        height = info.data.get("height_m")
        if height is not None and value >= height:
            raise ValueError(f"the fork must be below the tree's height ({height} m)")
        return value


class CanopyConfig(_Section):
    """Leaf clusters along the leaders. Porosity is what the LiDAR sees through."""

    clusters_per_m: PositiveFloat = Field(
        3.0, description="Leaf clusters per metre of leader (canopy density)."
    )
    cluster_radius_m: PositiveFloat = Field(0.3, description="Mean radius of a leaf cluster.")
    cluster_radius_sd_m: NonNegativeFloat = Field(0.06, description="SD of the cluster radius.")
    start_height_m: NonNegativeFloat = Field(1.0, description="Lowest height with leaves.")
    porosity: Probability = Field(
        0.35, description="Probability that a ray entering a leaf cluster passes through it."
    )


class TrellisConfig(_Section):
    """Y-trellis: a post per bay that forks into two arms, with wires along each arm."""

    y_angle_deg: Annotated[float, Field(ge=5.0, le=60.0)] = Field(
        30.0, description="Angle of each trellis arm (and tree leader) from the vertical."
    )
    post_spacing_m: PositiveFloat = Field(9.0, description="Distance between posts in a row.")
    post_radius_m: PositiveFloat = Field(0.05, description="Radius of a post and its arms.")
    fork_height_m: PositiveFloat = Field(0.8, description="Height where the post forks.")
    top_height_m: PositiveFloat = Field(3.0, description="Height of the arm tips.")
    wire_heights_m: tuple[PositiveFloat, ...] = Field(
        (1.2, 1.8, 2.4), description="Heights of the wires on each arm."
    )
    wire_radius_m: PositiveFloat = Field(0.0025, description="Wire radius.")

    @field_validator("wire_heights_m")
    @classmethod
    def _wires_below_top(cls, value: tuple[float, ...], info: Any) -> tuple[float, ...]:
        top = info.data.get("top_height_m", math.inf)
        fork = info.data.get("fork_height_m", 0.0)
        for height in value:
            if not fork < height <= top:
                raise ValueError(
                    f"each wire height must lie between the fork ({fork} m) and the top ({top} m)"
                )
        return value


class TagConfig(_Section):
    """AprilTag brackets: vertical brackets along the rows, a tag facing each alley."""

    enabled: bool = True
    spacing_m: PositiveFloat = Field(5.0, description="Distance between brackets in a row.")
    size_m: PositiveFloat = Field(0.16, description="Edge of the tag's black square.")
    height_m: PositiveFloat = Field(1.0, description="Height of the tag centre above ground.")
    family: Literal["tag36h11"] = "tag36h11"
    occlusion_fraction: Annotated[float, Field(ge=0.0, lt=1.0)] = Field(
        0.0,
        description="Fraction of each tag plate hidden by leaves hanging in front of it, "
        "from the top edge down.",
    )
    survey_error_m: NonNegativeFloat = Field(
        0.01, description="SD per axis of the surveyed tag positions given to the nav stack."
    )


class LightingConfig(_Section):
    """The sun: a directional light, for the camera."""

    sun_elevation_deg: Annotated[float, Field(gt=0.0, le=90.0)] = 50.0
    sun_azimuth_deg: float = Field(135.0, description="Clockwise from north, as a compass.")
    intensity: Annotated[float, Field(ge=0.0, le=2.0)] = Field(
        0.8, description="Diffuse intensity of the sun (0 = dark, 1 = bright)."
    )
    ambient: Annotated[float, Field(ge=0.0, le=1.0)] = 0.35


class TerrainConfig(_Section):
    """Ground: flat, sloped or rough (a heightfield)."""

    roughness_m: NonNegativeFloat = Field(
        0.0, description="RMS height of the ground roughness (0 gives flat ground)."
    )
    roughness_wavelength_m: PositiveFloat = Field(
        1.5, description="Correlation length of the roughness."
    )
    slope_along_rows_deg: Annotated[float, Field(ge=-20.0, le=20.0)] = 0.0
    slope_across_rows_deg: Annotated[float, Field(ge=-20.0, le=20.0)] = 0.0
    resolution_m: Annotated[float, Field(gt=0.05, le=2.0)] = Field(
        0.25, description="Heightfield cell size."
    )
    friction: PositiveFloat = Field(0.9, description="Sliding friction of the ground.")

    @property
    def is_flat(self) -> bool:
        """True when the ground is a plane (no roughness, no slope)."""
        return (
            self.roughness_m == 0.0
            and self.slope_along_rows_deg == 0.0
            and self.slope_across_rows_deg == 0.0
        )


OBSTACLE_KINDS = ("bin", "branch", "trailer", "ladder", "person", "vehicle", "box", "cylinder")
"""What an obstacle can be; each kind has a default size (``orchard_sim.world.obstacles.KINDS``)."""


class WaypointConfig(_Section):
    """A point of a moving obstacle's path, in its alley's frame."""

    along_m: float = Field(description="Distance along the alley from the first tree.")
    offset_m: float = Field(0.0, description="Lateral offset from the alley centre-line (left +).")


class ObstacleConfig(_Section):
    """Something in an alley today: a bin, a fallen branch, a trailer, a person walking.

    Without ``path`` and ``remove_s`` it stands still for the whole run and is part of the
    static world (physics, the ray-casting BVH, the camera). With either it is a kinematic
    body: it stands at its position until ``start_s``, then walks ``path`` at ``speed_mps``
    (pausing ``pause_s`` at each waypoint, and waiting while the robot is in its way: see
    ``yield_m``), and is gone from ``remove_s`` on.
    """

    kind: Literal[OBSTACLE_KINDS] = Field(  # type: ignore[valid-type]
        "box", description="bin, branch, trailer, ladder, person, vehicle, box or cylinder."
    )
    alley: Annotated[int, Field(ge=0)] = Field(description="Alley index (0 = between rows 0, 1).")
    along_m: float = Field(description="Distance along the alley from the first tree.")
    offset_m: float = Field(0.0, description="Lateral offset from the alley centre-line (left +).")
    yaw_deg: float | None = Field(
        None, description="Heading relative to the alley (default: the kind's; 90 for a branch)."
    )
    size_m: tuple[PositiveFloat, PositiveFloat, PositiveFloat] | None = Field(
        None,
        description="Length, width, height (person, cylinder: diameter, -, height); default: "
        "the kind's real size.",
    )
    path: tuple[WaypointConfig, ...] = Field(
        (), description="Waypoints to walk after start_s, in the same alley's frame."
    )
    speed_mps: PositiveFloat | None = Field(
        None, description="Speed along the path (default: person 1.2, vehicle 1.5, others 1.0)."
    )
    start_s: NonNegativeFloat = Field(0.0, description="When it starts along its path.")
    pause_s: NonNegativeFloat = Field(0.0, description="Pause at each waypoint of the path.")
    remove_s: PositiveFloat | None = Field(
        None, description="When it is taken away (gone from then on); None: never."
    )
    yield_m: NonNegativeFloat | None = Field(
        None,
        description="A mover stops walking while the robot's chassis is within this distance "
        "ahead on its path, and walks on once it is clear (someone who sees the robot and lets "
        "it pass; 0: walks on blind). Default: person 1.0, vehicle 3.0, others 0.",
    )

    @model_validator(mode="after")
    def _cylinders_stand_still(self) -> ObstacleConfig:
        if self.kind == "cylinder" and (self.path or self.remove_s is not None):
            raise ValueError("a cylinder cannot move or be removed: use kind box or person")
        return self


MAX_TREES = 20_000
"""The largest orchard a scenario may ask for (rows x trees per row): about 35 ha at 6 m x 3 m.
Measured on the 2-core, 24 GiB machine (`orchard-sim world`, tags off): 10,800 trees (a 20 ha
block) build in 9 s and 1.0 GiB; 200,000 (the old bounds' product) took 2.6 min and 15.6 GiB
before a run had even built its ray-casting structures."""


class OrchardConfig(_Section):
    """The orchard block: rows of Y-trained trees on a trellis, headlands, terrain."""

    n_rows: Annotated[int, Field(ge=2, le=200)] = 4
    trees_per_row: Annotated[int, Field(ge=2, le=1000)] = Field(
        20, description=f"Trees per row; n_rows x trees_per_row at most {MAX_TREES}."
    )
    row_spacing_m: PositiveFloat = 6.0
    tree_spacing_m: PositiveFloat = 3.0
    row_heading_deg: float = Field(
        0.0, description="Direction of the rows, counter-clockwise from east (ENU)."
    )
    row_curvature_per_m: Annotated[float, Field(ge=-0.02, le=0.02)] = Field(
        0.0, description="Curvature of the rows (1/radius); 0 gives straight rows."
    )
    headland_width_m: Annotated[float, Field(ge=3.0)] = Field(
        6.0, description="Open ground beyond the row ends for U-turns."
    )
    missing_tree_probability: Probability = 0.0
    position_jitter_m: NonNegativeFloat = Field(
        0.05, description="SD of each tree's planting error around its nominal position."
    )
    survey_path: Path | None = Field(
        None, description="Build the orchard from this survey CSV instead of generating it."
    )
    tree: TreeConfig = TreeConfig()
    canopy: CanopyConfig = CanopyConfig()
    trellis: TrellisConfig = TrellisConfig()
    tags: TagConfig = TagConfig()
    terrain: TerrainConfig = TerrainConfig()
    lighting: LightingConfig = LightingConfig()

    @field_validator("trees_per_row")
    @classmethod
    def _buildable(cls, value: int, info: Any) -> int:
        n_rows = info.data.get("n_rows")
        if n_rows is not None and n_rows * value > MAX_TREES:
            raise ValueError(
                f"{n_rows} rows x {value} = {n_rows * value} trees: at most {MAX_TREES} "
                "(a larger orchard does not fit this machine's memory and time)"
            )
        return value

    @field_validator("trellis")
    @classmethod
    def _trees_above_the_fork(cls, value: TrellisConfig, info: Any) -> TrellisConfig:
        tree = info.data.get("tree")
        if tree is not None and tree.height_m <= value.fork_height_m:
            raise ValueError(
                f"fork_height_m = {value.fork_height_m}: the trees (tree.height_m = "
                f"{tree.height_m}) must stand above the trellis fork"
            )
        return value

    @field_validator("row_curvature_per_m")
    @classmethod
    def _curvature_keeps_rows_apart(cls, value: float, info: Any) -> float:
        n_rows = info.data.get("n_rows", 1)
        spacing = info.data.get("row_spacing_m", 6.0)
        width_m = (n_rows - 1) * spacing
        if value != 0.0 and abs(value) * width_m >= 0.5:
            raise ValueError(
                f"radius {1 / abs(value):.0f} m is too tight for an orchard {width_m:.0f} m wide "
                f"(need |curvature| * width < 0.5)"
            )
        return value


class RobotConfig(_Section):
    """The Scout 2.0's limits and the cruise speed of the run."""

    speed_mps: Annotated[float, Field(gt=0.0, le=1.5)] = Field(
        1.0, description="Cruise speed along the alleys (Scout 2.0 top speed: 1.5 m/s)."
    )
    turn_speed_mps: Annotated[float, Field(gt=0.0, le=1.5)] = Field(
        0.6, description="Speed in headland U-turns."
    )
    max_angular_rate_radps: PositiveFloat = Field(1.5, description="Yaw-rate limit.")
    max_accel_mps2: PositiveFloat = Field(1.0, description="Linear acceleration limit.")
    max_angular_accel_radps2: PositiveFloat = Field(3.0, description="Yaw acceleration limit.")
    skid_track_factor: Annotated[float, Field(ge=1.0, le=4.0)] = Field(
        2.3,
        description=(
            "Effective track / geometric track used to map yaw rate to wheel speeds: a skid-steer "
            "robot turns slower than its wheel speeds imply. Measured in this simulation on flat "
            "ground (see tests/robot/test_drive_physics.py)."
        ),
    )


class SimConfig(_Section):
    """Time: the physics step, the control rate, and when a run stops."""

    physics_step_s: Annotated[float, Field(ge=1e-4, le=0.01)] = Field(
        0.002,
        description="MuJoCo's time step; from 0.1 ms (a finer step makes a run of minutes "
        "take hours) to 10 ms.",
    )
    control_rate_hz: PositiveFloat = 50.0
    max_duration_s: PositiveFloat = Field(600.0, description="A run stops after this sim time.")
    compute_delay: Literal["none", "measured"] = Field(
        "none",
        description="none: a command acts from the control period it was computed in. "
        "measured: the nav stack's wall time for that period (its localizer updates, estimate "
        "and controller), times compute_time_scale, delays the command in simulated time "
        "(rounded up to control periods; the previous command holds meanwhile). Wall time "
        "varies from run to run, so measured runs are not reproducible.",
    )
    compute_time_scale: PositiveFloat = Field(
        1.0,
        description="How many times slower the robot's computer runs the nav stack than this "
        "one (measured mode).",
    )
    physics_tiling: Literal["auto", "on", "off"] = Field(
        "auto",
        description="on: MuJoCo holds only the trunks, posts and obstacles in the 20 m tiles "
        "around the robot, compiled again as it moves (a 20 ha block steps as fast as 400 "
        "trees); the results are the same to the bit. auto: on above 2,000 trees.",
    )
    stamps_in_whole_ns: bool = Field(
        False,
        description="Round every sensor stamp to a whole nanosecond, as a ROS driver's stamps "
        "are: a run's ROS 2 bag then replays bit for bit (without it, the bag's stamps are "
        "within 0.5 ns of the run's). Off by default: the committed study tables were made "
        "without it.",
    )

    @field_validator("control_rate_hz")
    @classmethod
    def _control_divides_physics(cls, value: float, info: Any) -> float:
        step = info.data.get("physics_step_s")
        if step is not None:
            steps_per_period(value, step)  # raises ValueError naming the rule
        return value

    @property
    def physics_steps_per_control(self) -> int:
        """Number of physics steps in one control period."""
        return steps_per_period(self.control_rate_hz, self.physics_step_s)


class _SensorSection(_Section):
    enabled: bool = True
    rate_hz: PositiveFloat
    latency_s: NonNegativeFloat = 0.0


class LidarConfig(_SensorSection):
    """A spinning multi-beam LiDAR (defaults: Velodyne VLP-16 / Leishen C16)."""

    preset: Literal["vlp16", "c16", "hdl32"] = Field(
        "vlp16", description="Channel pattern (elevations and firing order)."
    )
    rate_hz: PositiveFloat = 10.0
    columns: Annotated[int, Field(ge=36, le=7200)] = Field(
        1800, description="Firings per revolution (1800 = 0.2 degree at 10 Hz)."
    )
    min_range_m: NonNegativeFloat = 0.3
    max_range_m: PositiveFloat = 100.0
    range_noise_m: NonNegativeFloat = Field(0.03, description="SD of the range noise.")
    dropout_probability: Probability = Field(
        0.02, description="Probability that a return is lost (dust, low reflectivity)."
    )
    pose_groups: Annotated[int, Field(ge=1, le=1800)] = Field(
        90,
        description="Column groups per sweep that share one interpolated sensor pose "
        "(must divide columns; 90 groups at 10 Hz = 1.1 ms each).",
    )

    @field_validator("pose_groups")
    @classmethod
    def _groups_divide_columns(cls, value: int, info: Any) -> int:
        columns = info.data.get("columns", 1800)
        if columns % value:
            raise ValueError(f"must divide columns ({columns})")
        return value


class ImuConfig(_SensorSection):
    """A consumer MEMS 9-axis IMU.

    Defaults: white-noise densities of the TDK InvenSense ICM-20948 datasheet (accelerometer
    230 ug/sqrt(Hz) = 2.3e-3 m/s^2/sqrt(Hz); gyroscope 0.015 deg/s/sqrt(Hz) = 2.6e-4
    rad/s/sqrt(Hz)); scale-factor tolerances of the same part (0.5 % and 1.5 %, taken as 2
    SD); bias random walks of the order used for consumer MEMS in VINS-Mono and Kalibr
    configurations. The scale factors and fixed errors are the unit's own (drawn from
    ``unit_seed``, the same across runs); the turn-on biases are drawn at every power-on.
    """

    rate_hz: PositiveFloat = 200.0
    accel_noise_density: NonNegativeFloat = 2.3e-3
    gyro_noise_density: NonNegativeFloat = 2.6e-4
    accel_bias_random_walk: NonNegativeFloat = 4.0e-4
    gyro_bias_random_walk: NonNegativeFloat = 3.0e-5
    accel_turn_on_bias_sd: NonNegativeFloat = 0.01
    gyro_turn_on_bias_sd: NonNegativeFloat = 0.002
    accel_scale_sd: NonNegativeFloat = 0.0025
    gyro_scale_sd: NonNegativeFloat = 0.0075
    accel_fixed_error_sd: NonNegativeFloat = 0.05
    gyro_fixed_error_sd: NonNegativeFloat = 0.005
    magnetic_field_enu_t: tuple[float, float, float] = Field(
        (0.0, 2.8e-5, -4.4e-5), description="Earth's field in ENU, tesla (mid-latitude north)."
    )
    magnetometer_noise_t: NonNegativeFloat = 3.0e-7
    unit_seed: Annotated[int, Field(ge=0)] = Field(
        0, description="Which physical unit: fixes its scale factors and fixed errors."
    )


class GnssConfig(_SensorSection):
    """An RTK GNSS receiver whose sky is masked by the orchard."""

    rate_hz: PositiveFloat = 10.0
    latency_s: NonNegativeFloat = 0.02
    origin_latitude_deg: Annotated[float, Field(ge=-89.0, le=89.0)] = 34.30
    origin_longitude_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = 108.07
    origin_height_m: float = Field(450.0, description="Ellipsoidal height of the origin.")
    n_satellites: Annotated[int, Field(ge=0, le=80)] = Field(
        24, description="Satellites above the elevation mask (GPS + BeiDou + Galileo)."
    )
    elevation_mask_deg: Annotated[float, Field(ge=0.0, le=60.0)] = 15.0
    rtk_min_clear: Annotated[int, Field(ge=4)] = Field(
        8, description="Clear satellites needed for an RTK fixed solution."
    )
    float_min_usable: Annotated[int, Field(ge=4)] = 6
    single_min_usable: Annotated[int, Field(ge=4)] = 4
    fixed_sigma_m: tuple[PositiveFloat, PositiveFloat] = Field(
        (0.015, 0.03), description="Horizontal and vertical SD of a fixed solution."
    )
    float_sigma_m: tuple[PositiveFloat, PositiveFloat] = (0.3, 0.6)
    single_sigma_m: tuple[PositiveFloat, PositiveFloat] = (2.0, 4.0)
    time_to_fix_s: NonNegativeFloat = Field(
        8.0, description="Mean time in good conditions to regain a fix after losing it."
    )
    fix_loss_rate_per_s: NonNegativeFloat = Field(
        0.5,
        description="Rate of losing a fix (cycle slips) with half the sky blocked; it scales "
        "with the square of the blocked fraction and is zero under an open sky.",
    )
    wrong_fix_rate_per_s: NonNegativeFloat = Field(
        0.01, description="Rate of wrong fixes per second near trees (half the sky blocked)."
    )
    wrong_fix_offset_m: NonNegativeFloat = Field(
        0.25, description="SD of a wrong fix's horizontal offset (wrong integer ambiguity)."
    )
    multipath_sigma_m: NonNegativeFloat = Field(
        0.03, description="SD of the multipath bias when half the sky is blocked."
    )
    multipath_time_constant_s: PositiveFloat = 5.0


class CameraConfig(_SensorSection):
    """An RGB camera rendered by MuJoCo (EGL, headless), at one of the Scout's camera mounts."""

    enabled: bool = False
    mount: Literal["front", "left", "right"] = Field(
        "front",
        description="front: 0.47 m ahead of the chassis centre, 0.29 m up, looking ahead; "
        "left / right: on the deck, 0.54 m up, looking square across the alley at the tags "
        "of the row beside the robot (the tags face the alley, so the front camera sees "
        "them edge-on).",
    )
    rate_hz: PositiveFloat = 10.0
    width_px: Annotated[int, Field(ge=32, le=4096)] = 1280
    height_px: Annotated[int, Field(ge=32, le=4096)] = 720
    fovy_deg: Annotated[float, Field(gt=5.0, lt=150.0)] = 60.0
    render_profile: Literal["fast", "quality"] = Field(
        "fast",
        description="fast: coarse tessellation, no anti-aliasing, geoms beyond "
        "cull_distance_m or outside the view cone hidden; quality: MuJoCo defaults.",
    )
    cull_distance_m: PositiveFloat = 20.0
    tag_detection_range_m: PositiveFloat = Field(
        12.0, description="Tags farther than this are never counted as detectable."
    )
    min_tag_pixels: PositiveFloat = Field(
        10.0,
        description="A frame is rendered only if some tag in view spans at least this many "
        "pixels across (foreshortening included); OpenCV's default minimum marker perimeter "
        "(3 % of 1280 px) is about 10 px an edge.",
    )


class WheelOdometryConfig(_SensorSection):
    """Quadrature encoders on the four wheels."""

    rate_hz: PositiveFloat = 50.0
    ticks_per_revolution: Annotated[int, Field(ge=1)] = 4096


class SensorsConfig(_Section):
    """The robot's sensors."""

    lidar: LidarConfig = LidarConfig()
    imu: ImuConfig = ImuConfig()
    gnss: GnssConfig = GnssConfig()
    camera: CameraConfig = CameraConfig()
    wheel_odometry: WheelOdometryConfig = WheelOdometryConfig()


class _ErrorSource(_Section):
    enabled: bool | None = Field(
        None,
        description="Switch this error source on or off; unset follows realism.profile "
        "(field: on, ideal: off).",
    )


class ExtrinsicErrorConfig(_ErrorSource):
    """The robot's calibration of its sensor mounts (LiDAR, IMU, GNSS antenna, camera).

    The true mounts are the model's sites; the robot believes them off by a drawn offset of
    the order a careful hand calibration leaves (LiDAR-IMU and camera-LiDAR calibration
    residuals of about 1 cm and a few tenths of a degree, e.g. Kalibr and LI-Init reports).
    """

    translation_sd_m: NonNegativeFloat = Field(0.01, description="SD per axis of the offset.")
    rotation_sd_deg: NonNegativeFloat = Field(0.3, description="SD per axis of the rotation.")


class WheelErrorConfig(_ErrorSource):
    """What the encoders' distance rests on: the believed rolling radius, and lost counts.

    A loaded pneumatic tyre rolls on a radius below its nominal one (J. Y. Wong, Theory of
    Ground Vehicles, ch. 1: 2-5 % for car tyres; the Scout's stiffer 330 mm wheels under
    15 kg each, about 1 %); wear and pressure add a unit-to-unit spread.
    """

    load_deflection: Annotated[float, Field(ge=0.0, le=0.1)] = Field(
        0.01,
        description="Relative shortening of the rolling radius under load (the robot "
        "believes the spec sheet's radius).",
    )
    radius_sd: Annotated[float, Field(ge=0.0, le=0.1)] = Field(
        0.005, description="Relative SD of a tyre's radius around nominal (wear, pressure)."
    )
    missed_count_probability: Annotated[float, Field(ge=0.0, le=0.1)] = Field(
        1e-4, description="Probability that an encoder count is lost (electrical noise)."
    )


class ImuErrorSourceConfig(_ErrorSource):
    """The IMU as the TDK ICM-20948 datasheet (DS-000189 v1.3) gives it, and its calibration.

    The unit's raw offsets are the datasheet's board-level tolerances (zero-g +-50 mg,
    zero-rate +-5 dps, taken as 2 SD); the robot's driver removes what its calibration found
    (accelerometer: the six-position fit; gyroscope: a standstill average), so what reaches
    the nav stack is the calibration residual, the cross-axis sensitivity (+-2 %) the
    six-position fit cannot see, the drift with temperature as the unit warms up (zero-g
    +-0.80 mg/degC, zero-rate +-0.05 dps/degC), 16-bit quantisation and saturation at the
    configured full scale. The magnetometer keeps a residual of its hard- and soft-iron
    calibration, reads the field of the steel posts beside the Earth's (a few uT within a
    metre: :mod:`orchard_sim.world.magnetics`), and the robot believes a field-model value
    for the site (the WMM's stated uncertainty: declination 0.4 deg, inclination 0.2 deg,
    intensity 1 %), not the field the simulation uses.
    """

    accel_zero_g_sd_mps2: NonNegativeFloat = Field(0.245, description="Board-level zero-g SD.")
    gyro_zero_rate_sd_radps: NonNegativeFloat = Field(0.0436, description="Zero-rate SD.")
    accel_cross_axis_sd: NonNegativeFloat = Field(0.01, description="Cross-axis sensitivity SD.")
    gyro_cross_axis_sd: NonNegativeFloat = Field(0.01, description="Cross-axis sensitivity SD.")
    accel_tempco_sd_mps2_per_k: NonNegativeFloat = Field(
        0.0039, description="SD of the zero-g drift with temperature."
    )
    gyro_tempco_sd_radps_per_k: NonNegativeFloat = Field(
        4.4e-4, description="SD of the zero-rate drift with temperature."
    )
    warm_up_k: NonNegativeFloat = Field(
        8.0, description="Temperature rise of the unit from power-on (electronics warm-up)."
    )
    warm_up_time_constant_s: PositiveFloat = Field(600.0, description="Warm-up time constant.")
    accel_full_scale_g: Literal[2, 4, 8, 16] = 4
    gyro_full_scale_dps: Literal[250, 500, 1000, 2000] = 500
    gyro_calibration_s: PositiveFloat = Field(
        10.0, description="Standstill averaged by the gyroscope's offset calibration."
    )
    mag_hard_iron_residual_t: NonNegativeFloat = Field(
        1.0e-6, description="SD per axis of the hard-iron offset left after calibration."
    )
    mag_soft_iron_residual: NonNegativeFloat = Field(
        0.01, description="SD of each element of the soft-iron matrix left after calibration."
    )
    site_declination_error_deg: NonNegativeFloat = Field(
        0.4, description="SD of the field model's declination error at the site."
    )
    site_inclination_error_deg: NonNegativeFloat = Field(
        0.2, description="SD of the field model's inclination error at the site."
    )
    site_intensity_error: NonNegativeFloat = Field(
        0.01, description="Relative SD of the field model's intensity error at the site."
    )
    post_axial_moment_am2: NonNegativeFloat = Field(
        30.0,
        description="Axial magnetic moment of a steel trellis post, induced by the site's "
        "vertical field (a 3 m galvanised tube of 100 mm x 3 mm wall, 2.8 l of steel, with "
        "the apparent susceptibility of a 30:1 rod, ~300, in 44 uT); 0 for wooden posts.",
    )
    post_embedment_m: NonNegativeFloat = Field(
        0.8, description="Depth of a post below the ground (where its lower pole is)."
    )


class GnssErrorSourceConfig(_ErrorSource):
    """An RTK receiver as the field shows one (defaults: u-blox ZED-F9P datasheet, UBX-17051259).

    Leaves attenuate each satellite's signal by what they block (a cluster of porosity p lets
    p of the power through: -10 log10 p dB), so a satellite is clear (carrier phase usable for
    fixing) above ``fix_cn0_dbhz`` and usable above ``track_cn0_dbhz``. The fixed solution's
    error is mostly time-correlated (multipath and residual atmosphere decay over minutes),
    the receiver reports an SD smaller than its true error, it needs ``time_to_first_fix_s``
    and ``rtk_convergence_s`` after power-on, the correction link drops out now and then, and
    the satellites move across the sky during the run. A satellite whose direct path a trunk
    or post blocks can still be tracked off a reflector behind the antenna (NLOS): its range
    is long by the extra path, which biases float and single solutions (a fixed solution's
    ambiguity check rejects the inconsistent satellite).
    """

    zenith_cn0_dbhz: PositiveFloat = Field(48.0, description="C/N0 of a satellite at zenith.")
    horizon_cn0_dbhz: PositiveFloat = Field(38.0, description="C/N0 at the elevation mask.")
    fix_cn0_dbhz: PositiveFloat = Field(
        35.0, description="C/N0 above which a satellite counts as clear for RTK."
    )
    track_cn0_dbhz: PositiveFloat = Field(
        25.0, description="C/N0 above which a satellite is tracked at all."
    )
    fixed_correlation_time_s: PositiveFloat = Field(
        120.0, description="Correlation time of the fixed solution's error (Gauss-Markov)."
    )
    fixed_correlated_fraction: Probability = Field(
        0.8, description="Share of the fixed solution's error variance that is correlated."
    )
    reported_sigma_ratio: PositiveFloat = Field(
        0.5, description="Reported SD / true SD: receivers are optimistic."
    )
    time_to_first_fix_s: NonNegativeFloat = Field(
        2.0, description="Power-on to the first fix (ZED-F9P hot start: 2 s)."
    )
    rtk_convergence_s: NonNegativeFloat = Field(
        10.0, description="First fix to RTK fixed (ZED-F9P: < 10 s), float meanwhile."
    )
    link_outage_rate_per_s: NonNegativeFloat = Field(
        1.0 / 300.0, description="Rate of correction-link outages (radio behind the rows)."
    )
    link_outage_mean_s: PositiveFloat = Field(15.0, description="Mean length of an outage.")
    correction_timeout_s: NonNegativeFloat = Field(
        10.0, description="Age of corrections after which the receiver falls back to single."
    )
    sky_rate_deg_per_min: NonNegativeFloat = Field(
        0.5, description="How fast satellites move across the sky (GNSS orbits: ~0.5 deg/min)."
    )
    nlos_max_range_m: NonNegativeFloat = Field(
        20.0,
        description="Trunks and posts farther than this from the antenna reflect too little "
        "to be tracked (0 turns reflections off).",
    )
    nlos_reflection_loss_db: NonNegativeFloat = Field(
        8.0,
        description="Power lost in a reflection (a rough surface and the RHCP antenna's "
        "rejection of the reversed polarisation: NLOS signals arrive 5-10 dB weaker, Groves "
        "et al. 2013).",
    )
    raim_exclusion_m: PositiveFloat = Field(
        5.0,
        description="A range whose residual exceeds this is excluded from the solution (the "
        "receiver's fault detection and exclusion, RAIM); smaller NLOS delays get through.",
    )
    nlos_max_incidence_deg: Annotated[float, Field(gt=0.0, le=90.0)] = Field(
        30.0,
        description="Largest angle between a reflector's specular direction and the "
        "antenna at which the reflection still reaches it (rough bark, the Fresnel zone).",
    )


class ClockError(_Section):
    """One sensor's time stamps against the robot's clock."""

    offset_sd_s: NonNegativeFloat = Field(0.0, description="SD of the constant offset.")
    jitter_sd_s: NonNegativeFloat = Field(0.0, description="SD of the per-message jitter.")


class ClockErrorConfig(_ErrorSource):
    """Per-sensor time offsets and jitter of the stamps against the robot's clock.

    Drivers stamp on arrival, not at the instant measured (no PTP / PPS synchronisation): a few
    ms, as temporal calibrations such as Kalibr's find on robots like this one. A message's
    stamp is earlier than the instant it measured by the offset plus the jitter.
    """

    imu: ClockError = ClockError(offset_sd_s=0.0005, jitter_sd_s=0.0001)
    lidar: ClockError = ClockError(offset_sd_s=0.002, jitter_sd_s=0.0005)
    gnss: ClockError = ClockError(offset_sd_s=0.005, jitter_sd_s=0.002)
    wheel_odometry: ClockError = ClockError(offset_sd_s=0.002, jitter_sd_s=0.001)
    camera: ClockError = ClockError(offset_sd_s=0.005, jitter_sd_s=0.002)


class LidarErrorSourceConfig(_ErrorSource):
    """A LiDAR as its factory calibration and the world leave it.

    Each laser's true elevation and range zero differ from the calibration the driver uses
    (Velodyne's per-laser corrections; the VLP-16 manual gives +-3 cm range accuracy); noise
    grows with range; a return needs enough power (reflectivity x cos(incidence) / range^2
    against the power of a 10 % target at the rated 100 m), which also gives the intensity;
    and the canopy is spatially coherent: whether a ray passes a leaf cluster is a property of
    the spot it enters (cells of ``canopy_cell_m``), the same in every sweep. The beam has a
    footprint (its size at the exit plus its divergence times the range): where it straddles
    an edge between two firings the return mixes both surfaces, and a trellis wire anywhere
    inside it returns (``orchard_sim/sensors/wire_footprint.py``), so wires are seen as
    often as a real sensor sees them, not only by the rays that cross their 5 mm.
    """

    elevation_sd_deg: NonNegativeFloat = Field(0.05, description="Per-laser elevation error.")
    range_offset_sd_m: NonNegativeFloat = Field(0.01, description="Per-laser range-zero error.")
    range_noise_per_m: NonNegativeFloat = Field(
        2.0e-4, description="Extra range-noise SD per metre of range."
    )
    rated_range_m: PositiveFloat = Field(100.0, description="Range of a 10 % target.")
    canopy_cell_m: PositiveFloat = Field(
        0.08, description="Size of the gaps and leaves a ray meets in a cluster."
    )
    beam_divergence_mrad: NonNegativeFloat = Field(
        3.0,
        description="Horizontal beam divergence (VLP-16 user manual: 3.0 mrad): a footprint "
        "that straddles an edge returns from both surfaces.",
    )
    beam_divergence_vertical_mrad: NonNegativeFloat = Field(
        1.5, description="Vertical beam divergence (VLP-16 user manual: 1.5 mrad)."
    )
    beam_exit_width_m: NonNegativeFloat = Field(
        0.0127, description="Beam width at the exit window (VLP-16 user manual: 12.7 mm)."
    )
    beam_exit_height_m: NonNegativeFloat = Field(
        0.0095, description="Beam height at the exit window (VLP-16 user manual: 9.5 mm)."
    )
    pulse_resolution_m: NonNegativeFloat = Field(
        0.75,
        description="Two surfaces closer in range than this merge into one return, a mixed "
        "pixel between them (a 5 ns pulse: c t / 2); farther apart the stronger wins.",
    )


class CameraErrorSourceConfig(_ErrorSource):
    """A real camera: its lens, its sensor, its exposure, and when it takes a frame.

    The lens distorts by Brown-Conrady coefficients of the order a calibration finds for a
    60-degree machine-vision lens (barrel distortion, k1 about -0.1; OpenCV's calibration
    sample finds -0.29 for a wider one), and the robot's calibration knows them with a small
    focal-length error; the sensor adds read and shot noise (a consumer CMOS: 2 DN read noise,
    about 8 DN at mid-grey); a frame integrates over its exposure, so turning blurs it; every
    frame is rendered (the camera cannot know where tags are) at the instant it is stamped.

    Exposure follows the light: auto exposure scales the exposure time so that the frame's
    mean level approaches a set-point (a fraction of the way per frame, as a camera's AE loop
    converges over a few frames), between the sensor's limits; a dark scene (low sun, shade)
    gets a long exposure and blurs more, and one darker than the longest exposure allows
    comes out dark and noisy. The rendered image is taken as linear light at ``exposure_s``.
    Looking towards the sun, light scattered in the lens veils the image: at ``theta``
    degrees from the sun a pixel gains ``k E / theta**2`` (the Stiles-Holladay law for the
    eye, k = 10 cd m^-2 lx^-1 deg^2, CIE 146:2002; ``lens_glare_coefficient`` is k for the
    lens, an assumed 2 for a field lens with dust on its front glass), relative to a white
    surface facing the sun; the sun's own disk saturates.
    """

    distortion: tuple[float, float, float, float, float] = Field(
        (-0.12, 0.02, 0.0005, -0.0003, 0.0),
        description="True lens distortion (k1, k2, p1, p2, k3), OpenCV's order.",
    )
    focal_error_sd: NonNegativeFloat = Field(
        0.002, description="Relative SD of the focal lengths the robot's calibration gives."
    )
    read_noise_dn: NonNegativeFloat = Field(2.0, description="Read-noise SD, digital numbers.")
    shot_noise_dn2_per_dn: NonNegativeFloat = Field(
        0.25, description="Shot-noise variance per DN of signal."
    )
    exposure_s: PositiveFloat = Field(
        0.004,
        description="Exposure time at which the rendered image is taken as it is, and auto "
        "exposure's first exposure at power-on: rotation blurs within it.",
    )
    auto_exposure: bool = Field(True, description="Auto exposure on (else exposure_s always).")
    auto_exposure_target_dn: Annotated[float, Field(gt=0.0, lt=255.0)] = Field(
        110.0, description="The frame mean auto exposure steers to (about mid-grey)."
    )
    auto_exposure_rate: Annotated[float, Field(gt=0.0, le=1.0)] = Field(
        0.5, description="Share of the log-error auto exposure corrects per frame."
    )
    min_exposure_s: PositiveFloat = Field(2e-5, description="Shortest exposure (20 us).")
    max_exposure_s: PositiveFloat = Field(
        0.02, description="Longest exposure auto exposure uses (within a 30 fps frame)."
    )
    lens_glare_coefficient: NonNegativeFloat = Field(
        2.0, description="k of the veiling glare k E / theta^2 (cd m^-2 lx^-1 deg^2); 0: none."
    )

    @model_validator(mode="after")
    def _exposure_limits(self) -> CameraErrorSourceConfig:
        if not self.min_exposure_s <= self.exposure_s <= self.max_exposure_s:
            raise ValueError(
                f"exposure_s = {self.exposure_s:g} is outside min_exposure_s .. max_exposure_s "
                f"({self.min_exposure_s:g} .. {self.max_exposure_s:g})"
            )
        return self


class GroundPatchConfig(_ErrorSource):
    """The ground under the tyres is not one friction: patches of wet grass and bare soil.

    Cells of ``patch_size_m`` are firm dry ground (``orchard.terrain.friction``), wet grass or
    loose bare soil, in the shares given, fixed for the orchard. Traction coefficients of a
    rubber tyre (Wong, Theory of Ground Vehicles, table 2.x; ASABE D497): firm dry soil and
    short dry grass about 0.8-0.9, loose or tilled soil about 0.6, wet grass 0.4-0.5.

    Grass covers the alleys: a LiDAR ray meeting the ground returns from inside the sward,
    an exponentially distributed depth below its top (``grass_penetration_m`` on average,
    clipped at the soil), so ground points lie a few centimetres above the soil, and farther
    up the grazing the ray (it enters the sward ``height / sin(grazing angle)`` before the
    soil). Alleys of a managed orchard are mown to 5-10 cm.
    """

    patch_size_m: PositiveFloat = Field(3.0, description="Size of a ground patch.")
    wet_grass_fraction: Probability = Field(0.15, description="Share of wet-grass patches.")
    wet_grass_friction: PositiveFloat = Field(0.45, description="Friction on wet grass.")
    bare_soil_fraction: Probability = Field(0.2, description="Share of bare-soil patches.")
    bare_soil_friction: PositiveFloat = Field(0.6, description="Friction on loose bare soil.")
    grass_height_m: NonNegativeFloat = Field(
        0.08, description="Height of the alleys' grass on the mapping day (mown: 5-10 cm)."
    )
    grass_penetration_m: NonNegativeFloat = Field(
        0.03, description="Mean depth below the grass top a LiDAR return comes from."
    )

    @model_validator(mode="after")
    def _shares_fit(self) -> GroundPatchConfig:
        if self.wet_grass_fraction + self.bare_soil_fraction > 1.0:
            raise ValueError(
                f"wet_grass_fraction + bare_soil_fraction = "
                f"{self.wet_grass_fraction + self.bare_soil_fraction:g} exceeds 1"
            )
        return self


class WindConfig(_ErrorSource):
    """Wind in the canopy: leaf clusters sway, so the gaps a ray finds move between sweeps.

    A cluster is pushed downwind by drag (proportional to the wind speed squared) and swings
    about that lean at its branch's natural frequency (fruit-tree branches: 1-3 Hz, e.g.
    James et al. 2006, Trees 20); gusts raise the speed by ``gust_factor`` for a part of each
    ``gust_period_s``. Defaults: a gentle breeze (Beaufort 3, 3.4-5.4 m/s) with the gust
    factor of open country, and a few centimetres of sway at 5 m/s.
    """

    speed_mps: NonNegativeFloat = Field(4.0, description="Mean wind speed at canopy height.")
    direction_deg: float = Field(
        240.0, description="Direction the wind blows from, clockwise from north."
    )
    gust_factor: Annotated[float, Field(ge=1.0, le=3.0)] = Field(
        1.5, description="Peak gust speed over the mean."
    )
    gust_period_s: PositiveFloat = Field(20.0, description="Time between gusts.")
    sway_m_at_5mps: NonNegativeFloat = Field(
        0.05, description="Downwind displacement of a leaf cluster in a 5 m/s wind."
    )
    sway_frequency_hz: PositiveFloat = Field(
        1.5, description="Natural frequency of a fruiting branch (each cluster within +-30 %)."
    )


class OrchardChangeConfig(_ErrorSource):
    """How the orchard changed between the mapping drive and the run (the run's orchard).

    A tree removed (disease, storm: of the order of 1 % of a block a season), leaf clusters
    pruned or fallen, and the rest grown (a season's growth): the prior map shows the orchard
    as it was.
    """

    removed_tree_fraction: Probability = Field(0.01, description="Trees gone since mapping.")
    pruned_cluster_fraction: Probability = Field(
        0.1, description="Leaf clusters gone since mapping (pruning, leaf fall)."
    )
    foliage_growth: Annotated[float, Field(ge=-0.5, le=1.0)] = Field(
        0.1, description="Relative growth of the remaining clusters' radii since mapping."
    )
    grass_growth_m: Annotated[float, Field(ge=-0.2, le=0.5)] = Field(
        0.05,
        description="Grass grown since mapping (with realism.ground: two to three weeks "
        "between mowings, a few cm a week in the growing season).",
    )


class MappingDayConfig(_ErrorSource):
    """The mapping drive is another day: its own sky, turn-on biases and noise draws.

    The orchard and the robot's units are the same.
    """


class RealismConfig(_Section):
    """How much of the field the simulation shows; each error source can be switched alone.

    The robot knows only its spec sheets and its calibration; the sources below are the ways
    the true units and the world differ from them.

    ``profile: field`` turns every source on (the scenarios shipped in ``scenarios/`` use it);
    ``ideal`` turns them off (for debugging and unit tests: the same numbers as before field
    realism existed). A source's ``enabled`` overrides the profile.
    """

    profile: Literal["ideal", "field"] = "ideal"
    day: Annotated[int, Field(ge=0)] = Field(
        0,
        description="Which day of the robot's work the run is: sensor noise, sky and turn-on "
        "biases differ between days (the mapping drive is day 1 under mapping_day).",
    )
    robot_serial: Annotated[int, Field(ge=0)] | None = Field(
        None,
        description="Which robot: fixes its calibration errors across runs; unset draws them "
        "from the run's seed.",
    )
    extrinsics: ExtrinsicErrorConfig = ExtrinsicErrorConfig()
    wheels: WheelErrorConfig = WheelErrorConfig()
    imu: ImuErrorSourceConfig = ImuErrorSourceConfig()
    gnss: GnssErrorSourceConfig = GnssErrorSourceConfig()
    clocks: ClockErrorConfig = ClockErrorConfig()
    lidar: LidarErrorSourceConfig = LidarErrorSourceConfig()
    camera: CameraErrorSourceConfig = CameraErrorSourceConfig()
    mapping_day: MappingDayConfig = MappingDayConfig()
    orchard_changes: OrchardChangeConfig = OrchardChangeConfig()
    wind: WindConfig = WindConfig()
    ground: GroundPatchConfig = GroundPatchConfig()

    SOURCES: ClassVar[tuple[str, ...]] = (
        "extrinsics",
        "wheels",
        "imu",
        "gnss",
        "clocks",
        "lidar",
        "camera",
        "mapping_day",
        "orchard_changes",
        "wind",
        "ground",
    )

    def on(self, source: str) -> bool:
        """Whether ``source`` (one of :attr:`SOURCES`) is simulated."""
        enabled = getattr(self, source).enabled
        return self.profile == "field" if enabled is None else bool(enabled)

    def active(self, source: str) -> Any:
        """The source's section when it is on, else None."""
        return getattr(self, source) if self.on(source) else None


class RouteConfig(_Section):
    """The mission: which alleys to cover, or a point to drive to."""

    alleys: tuple[Annotated[int, Field(ge=0)], ...] = Field(
        (0, 1),
        min_length=1,
        description="Alleys to cover in order, U-turning between them (serpentine planner).",
    )
    goal_xy_m: tuple[float, float] | None = Field(
        None, description="Goal of the point_to_point planner, world x, y."
    )


ParamValue = float | int | bool | str | None | list[float]


class NavConfig(_Section):
    """The navigation stack: components by registered name, and their parameters."""

    localizer: str = Field("gnss_ins_ekf", description="A registered localizer.")
    planner: str = Field("serpentine", description="A registered planner.")
    controller: str = Field("pure_pursuit", description="A registered controller.")
    local_planner: str = Field(
        "follow_path",
        description="A registered local planner between planner and controller "
        "(obstacle_avoidance to avoid obstacles).",
    )
    localizer_params: dict[str, ParamValue] = Field(default_factory=dict)
    planner_params: dict[str, ParamValue] = Field(default_factory=dict)
    controller_params: dict[str, ParamValue] = Field(default_factory=dict)
    local_planner_params: dict[str, ParamValue] = Field(default_factory=dict)
    map_path: str | None = Field(
        None,
        description="A prior point-cloud map (PCD) for localizers that need one (ndt); when "
        "absent it is built with the mapping route and cached.",
    )
    vector_map_path: str | None = Field(
        None,
        description="A vector-map folder (point/node/lane/dtlane CSV) to use instead of the "
        "one built from the survey.",
    )
    survey_error_m: NonNegativeFloat = Field(
        0.02, description="SD per axis of the surveyed post positions the vector map is built on."
    )

    @field_validator("localizer", "planner", "controller", "local_planner")
    @classmethod
    def _registered(cls, value: str, info: Any) -> str:
        try:
            registry.check_params(info.field_name, value, {})
        except registry.RegistryError as error:
            raise ValueError(str(error)) from None
        return value

    @field_validator(
        "localizer_params", "planner_params", "controller_params", "local_planner_params"
    )
    @classmethod
    def _known_params(cls, value: dict[str, ParamValue], info: Any) -> dict[str, ParamValue]:
        kind = info.field_name.removesuffix("_params")
        name = info.data.get(kind)
        if name is not None:
            try:
                registry.check_params(kind, name, value)
            except registry.RegistryError as error:
                raise ValueError(str(error)) from None
        return value


ROS_NAME = r"^/(?:[A-Za-z_][A-Za-z0-9_]*)(?:/[A-Za-z_][A-Za-z0-9_]*)*$"
"""An absolute ROS 2 topic name: ``/`` then tokens of letters, digits and ``_`` (not
starting with a digit), separated by single ``/``, no trailing ``/``."""

TopicName = Annotated[str, Field(pattern=ROS_NAME)]


class BagTopicsConfig(_Section):
    """Topic names of a run's ROS 2 bag (``orchard-sim run --bag``) and of a replayed one."""

    clock: TopicName = Field("/clock", description="rosgraph_msgs/Clock, every control period.")
    lidar: TopicName = Field("/points_raw", description="sensor_msgs/PointCloud2, each sweep.")
    imu: TopicName = Field("/imu/data", description="sensor_msgs/Imu (no orientation).")
    magnetic_field: TopicName = Field("/imu/mag", description="sensor_msgs/MagneticField.")
    gnss: TopicName = Field("/gnss/fix", description="sensor_msgs/NavSatFix.")
    gnss_nmea: TopicName = Field(
        "/gnss/nmea_sentence",
        description="nmea_msgs/Sentence: the receiver's GGA (fix quality and satellites, "
        "which NavSatFix cannot carry), as nmea_navsat_driver publishes it.",
    )
    camera_image: TopicName = Field("/camera/image_raw", description="sensor_msgs/Image, rgb8.")
    camera_info: TopicName = Field("/camera/camera_info", description="sensor_msgs/CameraInfo.")
    wheels: TopicName = Field(
        "/wheel/joint_states",
        description="sensor_msgs/JointState: each wheel's encoder angle (ticks x 2 pi / CPR).",
    )
    odometry_truth: TopicName = Field(
        "/ground_truth/odom", description="nav_msgs/Odometry of the true base_link."
    )
    odometry_estimate: TopicName = Field(
        "/localization/odom", description="nav_msgs/Odometry of the localizer's estimate."
    )
    plan: TopicName = Field("/plan", description="nav_msgs/Path: the planned path, once.")
    tf: TopicName = "/tf"
    tf_static: TopicName = "/tf_static"

    @model_validator(mode="after")
    def _distinct(self) -> BagTopicsConfig:
        seen: dict[str, str] = {}
        for name, topic in self.model_dump().items():
            if topic in seen:
                raise ValueError(f"{name} and {seen[topic]} are both {topic!r}")
            seen[topic] = name
        return self


class BagConfig(_Section):
    """What a run's ROS 2 bag holds and how (``orchard-sim run --bag DIR``)."""

    topics: BagTopicsConfig = BagTopicsConfig()
    sensor_qos: Literal["sensor_data", "reliable"] = Field(
        "sensor_data",
        description="QoS offered on the sensor topics: sensor_data (best effort, keep last "
        "5: rclcpp's SensorDataQoS, what drivers use) or reliable (keep last 10).",
    )
    point_type: Literal["float32", "float64"] = Field(
        "float32",
        description="x, y, z and time of each LiDAR point: float32 as Velodyne and Leishen "
        "drivers publish them (what PCL-based stacks such as LIO-SAM read), or float64 for a "
        "bag that replays bit for bit.",
    )
    camera: Literal["raw", "off"] = Field(
        "raw", description="Camera frames as sensor_msgs/Image (rgb8) + CameraInfo, or none."
    )
    compression: Literal["zstd", "none"] = Field("zstd", description="MCAP chunk compression.")


SENSOR_NAMES = ("lidar", "imu", "gnss", "wheel_odometry", "camera")
"""The sensors a fault can name (the scheduler's task names)."""

WHEEL_NAMES_IN_ORDER = ("front_left", "front_right", "rear_left", "rear_right")
"""The wheels in the order of a :class:`~nav_stack.messages.WheelOdometry`'s ``ticks``."""


class _FaultBase(_Section):
    """When a fault acts: from ``start_s`` for ``duration_s`` (simulated time)."""

    start_s: NonNegativeFloat = Field(description="When the fault begins (simulated seconds).")
    duration_s: PositiveFloat = Field(
        10.0, description="How long it lasts; the fault acts on readings sampled in the window."
    )

    @property
    def end_s(self) -> float:
        """When the fault ends."""
        return self.start_s + self.duration_s


class GnssOutageFault(_FaultBase):
    """Every satellite lost (a jammer, a shed): fixes of quality NONE, then RTK to re-fix."""

    kind: Literal["gnss_outage"]


class RtkLostFault(_FaultBase):
    """The RTK correction link is lost (radio, NTRIP): standalone fixes, then RTK to re-fix."""

    kind: Literal["rtk_lost"]


class LidarBlackoutFault(_FaultBase):
    """The LiDAR keeps publishing sweeps with no returns (window covered, laser fault)."""

    kind: Literal["lidar_blackout"]


class LidarSectorFault(_FaultBase):
    """Part of the LiDAR's window is blocked (mud): no returns within the sector."""

    kind: Literal["lidar_sector"]
    azimuth_deg: float = Field(
        0.0, description="Centre of the blocked sector, counter-clockwise from the LiDAR's x axis."
    )
    width_deg: Annotated[float, Field(gt=0.0, le=360.0)] = Field(
        90.0, description="Width of the blocked sector."
    )


class ImuSpikeFault(_FaultBase):
    """Something hits the IMU (a knock, a loose mount): an offset added to its readings."""

    kind: Literal["imu_spike"]
    duration_s: PositiveFloat = Field(0.1, description="How long the spike lasts.")
    accel_mps2: tuple[float, float, float] = Field(
        (20.0, 0.0, 0.0), description="Added to the specific force (IMU frame)."
    )
    gyro_radps: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Added to the angular rate (IMU frame)."
    )


class ImuBiasStepFault(_FaultBase):
    """The IMU's biases jump (a temperature step, a shock) and stay for ``duration_s``."""

    kind: Literal["imu_bias_step"]
    duration_s: PositiveFloat = Field(1e9, description="How long the step lasts (default: on).")
    accel_mps2: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Accelerometer bias step (IMU frame)."
    )
    gyro_radps: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.01), description="Gyro bias step (IMU frame)."
    )


class EncoderStuckFault(_FaultBase):
    """One wheel's encoder stops counting; the counts it missed stay missed."""

    kind: Literal["encoder_stuck"]
    wheel: Literal[WHEEL_NAMES_IN_ORDER] = Field(  # type: ignore[valid-type]
        "front_left", description="front_left, front_right, rear_left or rear_right."
    )


class FrozenStreamFault(_FaultBase):
    """A driver hangs and republishes its last message with fresh stamps (stale content)."""

    kind: Literal["frozen"]
    sensor: Literal[SENSOR_NAMES] = Field(  # type: ignore[valid-type]
        description="lidar, imu, gnss, wheel_odometry or camera."
    )


class KidnapFault(_Section):
    """The robot is moved at ``start_s`` (lifted and put down, a slide on wet ground)."""

    kind: Literal["kidnap"]
    start_s: NonNegativeFloat = Field(description="When the robot is moved.")
    offset_m: tuple[float, float] = Field(
        description="How far it is moved, in its own frame at that moment (forward, left)."
    )
    yaw_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = Field(
        0.0, description="How far it is turned (counter-clockwise)."
    )

    @property
    def duration_s(self) -> float:
        """A kidnap is instantaneous."""
        return 0.0

    @property
    def end_s(self) -> float:
        """The instant it is moved."""
        return self.start_s


FaultConfig = Annotated[
    GnssOutageFault
    | RtkLostFault
    | LidarBlackoutFault
    | LidarSectorFault
    | ImuSpikeFault
    | ImuBiasStepFault
    | EncoderStuckFault
    | FrozenStreamFault
    | KidnapFault,
    Field(discriminator="kind"),
]
"""One scheduled fault (``faults:`` in a scenario; ``kind`` says which)."""

FAULT_SENSOR: dict[str, str | None] = {
    "gnss_outage": "gnss",
    "rtk_lost": "gnss",
    "lidar_blackout": "lidar",
    "lidar_sector": "lidar",
    "imu_spike": "imu",
    "imu_bias_step": "imu",
    "encoder_stuck": "wheel_odometry",
    "frozen": None,
    "kidnap": None,
}
"""The sensor each kind of fault acts on (None: named by the fault, or none)."""


def fault_sensor(fault: Any) -> str | None:
    """The sensor a fault acts on (None for a kidnap)."""
    return getattr(fault, "sensor", None) or FAULT_SENSOR[fault.kind]


class Scenario(_Section):
    """A whole scenario: what orchard, what robot, how long, what route."""

    name: Annotated[str, Field(min_length=1, max_length=120)] = "scenario"
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0
    orchard: OrchardConfig = OrchardConfig()
    robot: RobotConfig = RobotConfig()
    sim: SimConfig = SimConfig()
    sensors: SensorsConfig = SensorsConfig()
    route: RouteConfig = RouteConfig()
    nav: NavConfig = NavConfig()
    realism: RealismConfig = RealismConfig()
    obstacles: tuple[ObstacleConfig, ...] = Field(
        (), description="Obstacles in the alleys today (not in the orchard's prior map)."
    )
    bag: BagConfig = BagConfig()
    faults: tuple[FaultConfig, ...] = Field(
        (),
        description="Scheduled faults (GNSS outage, RTK lost, LiDAR blackout or blocked "
        "sector, IMU spike or bias step, encoder stuck, a frozen stream, a kidnap); the "
        "mapping drive of a prior map has none.",
    )

    @field_validator("route")
    @classmethod
    def _route_alleys_exist(cls, value: RouteConfig, info: Any) -> RouteConfig:
        orchard = info.data.get("orchard")
        if orchard is not None and orchard.survey_path is None:
            n_alleys = orchard.n_rows - 1
            for alley in value.alleys:
                if alley >= n_alleys:
                    raise ValueError(
                        f"alley {alley} does not exist: {orchard.n_rows} rows have alleys "
                        f"0..{n_alleys - 1}"
                    )
        check_turns(value.alleys)
        return value

    @field_validator("obstacles")
    @classmethod
    def _obstacle_alleys_exist(
        cls, value: tuple[ObstacleConfig, ...], info: Any
    ) -> tuple[ObstacleConfig, ...]:
        orchard = info.data.get("orchard")
        if orchard is not None and orchard.survey_path is None:
            for obstacle in value:
                if obstacle.alley >= orchard.n_rows - 1:
                    raise ValueError(
                        f"obstacle in alley {obstacle.alley}: {orchard.n_rows} rows have alleys "
                        f"0..{orchard.n_rows - 2}"
                    )
        return value

    @field_validator("faults")
    @classmethod
    def _faults_name_enabled_sensors(
        cls, value: tuple[FaultConfig, ...], info: Any
    ) -> tuple[FaultConfig, ...]:
        sensors = info.data.get("sensors")
        for fault in value:
            sensor = fault_sensor(fault)
            if sensors is not None and sensor is not None and not getattr(sensors, sensor).enabled:
                raise ValueError(
                    f"a {fault.kind} fault on {sensor}, which is not enabled "
                    f"(sensors.{sensor}.enabled)"
                )
        return value


def format_validation_error(source: str, error: ValidationError) -> str:
    """One line: the file, the first failing field as a dotted path, its value, the rule.

    A value whose repr passes 200 characters (a long list) is cut there.
    """
    first = error.errors()[0]
    location = ".".join(str(part) for part in first["loc"]) or "(top level)"
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        message = "unknown field"
    value = first.get("input")
    context = first.get("ctx") or {}
    if "field" in context:  # raised on the section (loose_scalar): name the field itself
        location = f"{location}.{context['field']}" if first["loc"] else str(context["field"])
        value = context["value"]
    shown = repr(value) if not isinstance(value, dict) else "{...}"
    if len(shown) > 200:
        shown = shown[:200] + "..."
    return f"{source}: {location} = {shown}: {message}"


def _kind(data: Any) -> str:
    """What a parsed YAML document is, for a message: 'a list', 'a number', ..."""
    if isinstance(data, list):
        return "a list"
    if isinstance(data, bool):
        return "true/false"
    if isinstance(data, int | float):
        return "a number"
    if isinstance(data, str):
        return "a string"
    return type(data).__name__


def scenario_from_dict(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a scenario given as a mapping.

    Args:
        data: The parsed YAML mapping.
        source: What to call the input in error messages (usually the file path).

    Returns:
        The validated, frozen scenario.

    Raises:
        ScenarioError: With a one-line message naming the source, field, value and rule.
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: the scenario must be a YAML mapping, not {_kind(data)}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as error:
        raise ScenarioError(format_validation_error(source, error)) from None


class _StrictYamlLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing duplicate keys and anchors/aliases.

    A duplicated key would otherwise win silently (the schema is strict, so the file must
    be); aliases can expand without bound (the "billion laughs"), and a scenario does not
    need them (a sweep's grid shares values instead).
    """

    def compose_node(self, parent: Any, index: Any) -> Any:
        """A node, unless it is an alias."""
        if self.check_event(yaml.AliasEvent):
            raise yaml.constructor.ConstructorError(
                None, None, "aliases (*name) are not allowed", self.peek_event().start_mark
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        """A mapping, unless a key repeats."""
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, str | int | float | bool) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            if isinstance(key, str | int | float | bool):
                seen.add(key)
        return super().construct_mapping(node, deep)


def read_yaml_file(path: Path, what: str) -> Any:
    """Parse a YAML file (a scenario, sweep, gate or robot description: ``what``).

    Raises:
        ScenarioError: One line naming the file, and the line of a YAML syntax error.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ScenarioError(f"{path}: cannot read the {what}: {error.strerror}") from None
    except UnicodeDecodeError as error:
        raise ScenarioError(f"{path}: the {what} is not UTF-8 text (byte {error.start})") from None
    try:
        return yaml.load(text, Loader=_StrictYamlLoader)
    except yaml.constructor.ConstructorError as error:
        mark = error.problem_mark
        where = f":{mark.line + 1}" if mark is not None else ""
        raise ScenarioError(f"{path}{where}: {error.problem}") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ScenarioError(f"{path}: not valid YAML{where}") from None


def read_scenario_data(path: str | Path) -> dict[str, Any]:
    """Read a scenario YAML file as a mapping, relative paths in it resolved against its folder.

    Raises:
        ScenarioError: If the file is missing, is not YAML or is not a mapping.
    """
    path = Path(path)
    data = read_yaml_file(path, "scenario")
    if data is None:
        raise ScenarioError(f"{path}: the scenario is empty (write {{}} for every default)")
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: the scenario must be a YAML mapping, not {_kind(data)}")
    for section, key in (
        ("orchard", "survey_path"),
        ("nav", "vector_map_path"),
        ("nav", "map_path"),
    ):
        table = data.get(section)
        value = table.get(key) if isinstance(table, dict) else None
        if isinstance(value, str) and not Path(value).is_absolute():
            data[section][key] = str(path.parent / value)
    return data


def load_scenario(path: str | Path, seed: int | None = None) -> Scenario:
    """Read and validate a scenario YAML file.

    Args:
        path: The scenario file.
        seed: If given, replaces the scenario's seed.

    Returns:
        The validated scenario. Relative ``orchard.survey_path`` and ``nav.vector_map_path``
        are resolved against the scenario file's folder.

    Raises:
        ScenarioError: If the file is missing, is not YAML, or does not validate.
    """
    data = read_scenario_data(path)
    if seed is not None:
        data["seed"] = seed
    return scenario_from_dict(data, source=str(path))


def scenario_to_yaml(scenario: Scenario) -> str:
    """The resolved scenario (every default filled in) as YAML, for the results folder."""
    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)
