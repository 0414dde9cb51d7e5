"""Turn an orchard layout and the Scout into a MuJoCo model with ``mujoco.MjSpec``.

All static geometry is added to the world body (MuJoCo's midphase then prunes it with one
bounding-volume hierarchy) and island sleeping is enabled; both matter for speed in a
400-tree orchard. Leaves, tags and wires take part in rendering and ray casting but not in
collisions; trunks, posts, arms, brackets and obstacles collide with the robot.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import mujoco
import numpy as np

from nav_stack.atomic_io import atomic_file
from orchard_sim.config import LightingConfig, RobotConfig, ScenarioError
from orchard_sim.robot.scout import RIDE_HEIGHT_M, ROBOT_PREFIX, robot_xml_path
from orchard_sim.world.geometry import MUJOCO_GROUP, GeomCategory, Primitives, static_primitives
from orchard_sim.world.layout import OrchardLayout
from orchard_sim.world.obstacles import MOVER_PREFIX, ObstacleCourse
from orchard_sim.world.tags import (
    BLACK_CELLS,
    CELLS_WITH_BORDER,
    TAG36H11_IDS,
    plate_mesh,
    tag_image,
)

NEAR_PLANE_M = 0.05
"""The cameras' near clipping plane: nearer than any ground or leaf a mount can see."""

FAR_PLANE_M = 1000.0
"""Their far plane: past the farthest corner of a 20 ha block."""

TAG_HALF_THICKNESS_M = 0.004
"""Half the thickness of a tag plate (the box primitive of geometry.py has the same)."""

GEOM_PREFIX: dict[GeomCategory, str] = {
    GeomCategory.GROUND: "ground",
    GeomCategory.TREE: "tree",
    GeomCategory.CANOPY: "canopy",
    GeomCategory.POST: "post",
    GeomCategory.WIRE: "wire",
    GeomCategory.TAG: "tag",
    GeomCategory.OBSTACLE: "obstacle",
}
"""Geom names are ``<prefix>_<element>_<n>``; the robot's geoms start with ``scout/``."""

RGBA: dict[GeomCategory, tuple[float, float, float, float]] = {
    GeomCategory.GROUND: (0.42, 0.36, 0.26, 1.0),
    GeomCategory.TREE: (0.36, 0.25, 0.16, 1.0),
    GeomCategory.CANOPY: (0.22, 0.48, 0.18, 1.0),
    GeomCategory.POST: (0.62, 0.62, 0.60, 1.0),
    GeomCategory.WIRE: (0.75, 0.75, 0.78, 1.0),
    GeomCategory.TAG: (0.95, 0.95, 0.95, 1.0),
    GeomCategory.OBSTACLE: (0.85, 0.35, 0.10, 1.0),
}

COLLIDES = {GeomCategory.TREE, GeomCategory.POST, GeomCategory.OBSTACLE}
"""Static categories that collide with the robot (contype/conaffinity bit 1)."""

GROUND_BIT = 2
"""Contact bit of the ground: the tyre spheres and the chassis collide with it."""


def _add_ground(spec: mujoco.MjSpec, layout: OrchardLayout) -> None:
    terrain = layout.terrain
    centre = terrain.centre_xy_m
    half_x, half_y = 0.5 * terrain.size_xy_m[0], 0.5 * terrain.size_xy_m[1]
    common = {
        "name": "ground",
        "group": MUJOCO_GROUP[GeomCategory.GROUND],
        "rgba": RGBA[GeomCategory.GROUND],
        "contype": GROUND_BIT,
        "conaffinity": GROUND_BIT,
        "condim": 3,
        "friction": [terrain.friction, 0.01, 0.001],
    }
    if terrain.flat:
        spec.worldbody.add_geom(
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[half_x, half_y, 0.1],
            pos=[centre[0], centre[1], 0.0],
            **common,
        )
        return
    heights = terrain.heights_m
    h_min, h_max = float(heights.min()), float(heights.max())
    elevation = max(h_max - h_min, 1e-3)
    n_y, n_x = heights.shape
    spec.add_hfield(
        name="terrain",
        size=[half_x, half_y, elevation, 0.5],
        nrow=n_y,
        ncol=n_x,
        userdata=((heights - h_min) / elevation).ravel().tolist(),
    )
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname="terrain",
        pos=[centre[0], centre[1], h_min],
        **common,
    )


def _add_tag_assets(spec: mujoco.MjSpec, layout: OrchardLayout) -> None:
    """One texture and material per tag, and the plate mesh they share."""
    tags = layout.tags
    if len(tags.tag_id) == 0:
        return
    if len(tags.tag_id) > TAG36H11_IDS:
        raise ScenarioError(
            f"orchard.tags: {len(tags.tag_id) // 2} brackets need {len(tags.tag_id)} tag ids, "
            f"tag36h11 has {TAG36H11_IDS}; raise orchard.tags.spacing_m (now "
            f"{layout.config.tags.spacing_m} m) or set orchard.tags.enabled: false"
        )
    half_plate = 0.5 * tags.size_m * CELLS_WITH_BORDER / BLACK_CELLS
    vertices, faces, texcoord = plate_mesh(TAG_HALF_THICKNESS_M, half_plate)
    spec.add_mesh(
        name="tag_plate",
        uservert=vertices.ravel().tolist(),
        userface=faces.ravel().tolist(),
        usertexcoord=texcoord.ravel().tolist(),
    )
    for tag_id in tags.tag_id:
        image = tag_image(int(tag_id))
        texture = spec.add_texture(
            name=f"tag_{tag_id}",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            width=image.shape[1],
            height=image.shape[0],
            nchannel=3,
        )
        texture.data = image.tobytes()
        material = spec.add_material(name=f"tag_{tag_id}")
        material.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = f"tag_{tag_id}"


def _add_static(spec: mujoco.MjSpec, prims: Primitives, textured_tags: bool) -> None:
    counters: dict[tuple[int, int], int] = {}
    world = spec.worldbody
    for i in range(len(prims)):
        category = GeomCategory(int(prims.category[i]))
        element = int(prims.element[i])
        key = (int(category), element)
        n = counters.get(key, 0)
        counters[key] = n + 1
        collides = category in COLLIDES
        geom = world.add_geom(
            name=f"{GEOM_PREFIX[category]}_{element}_{n}",
            type=mujoco.mjtGeom(int(prims.kind[i])),
            size=prims.size[i],
            pos=prims.pos_m[i],
            quat=prims.quat_wxyz[i],
            group=MUJOCO_GROUP[category],
            rgba=RGBA[category],
            contype=1 if collides else 0,
            conaffinity=1 if collides else 0,
            condim=3,
        )
        if category == GeomCategory.TAG and textured_tags:
            # The same plate as the box, as a mesh with the tag image on its front face.
            geom.type = mujoco.mjtGeom.mjGEOM_MESH
            geom.meshname = "tag_plate"
            geom.material = f"tag_{element}"
            geom.rgba = [1.0, 1.0, 1.0, 1.0]


def towards_sun(light: LightingConfig) -> np.ndarray:
    """Unit vector (3,) from the orchard to the sun, world ENU."""
    elevation, azimuth = np.radians(light.sun_elevation_deg), np.radians(light.sun_azimuth_deg)
    return np.array(
        [
            np.sin(azimuth) * np.cos(elevation),
            np.cos(azimuth) * np.cos(elevation),
            np.sin(elevation),
        ]
    )


def _add_lighting(spec: mujoco.MjSpec, layout: OrchardLayout, render_profile: str) -> None:
    """The sun (direction and intensity from the scenario), ambient light and a sky."""
    light = layout.config.lighting
    spec.worldbody.add_light(
        name="sun",
        pos=[*layout.terrain.centre_xy_m, 50.0],
        dir=(-towards_sun(light)).tolist(),
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        castshadow=render_profile == "quality",
        diffuse=[light.intensity] * 3,
        ambient=[0.0] * 3,
        specular=[0.1] * 3,
    )
    # The headlight carries the sky's ambient light (shadows are not black) and nothing else.
    spec.visual.headlight.diffuse = [0.0, 0.0, 0.0]
    spec.visual.headlight.ambient = [light.ambient] * 3
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.72, 0.95],
        rgb2=[0.95, 0.97, 1.0],
        width=64,
        height=64,
    )


def build_spec(
    layout: OrchardLayout,
    robot: RobotConfig | None = None,
    start_xy_yaw: tuple[float, float, float] | None = None,
    physics_step_s: float = 0.002,
    render_profile: str = "fast",
    offscreen_size: tuple[int, int] = (1280, 720),
    course: ObstacleCourse | None = None,
    static: Primitives | None = None,
) -> mujoco.MjSpec:
    """The orchard and the Scout as an editable ``MjSpec`` (see :func:`build_model`)."""
    del robot  # The robot's limits live in the drive; its geometry is in assets/scout.
    spec = mujoco.MjSpec()
    spec.modelname = "orchard"
    spec.option.timestep = physics_step_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    if render_profile == "fast":
        # Coarse tessellation, no multisampling, no shadows: 0.2 -> 15+ frames/s (NOTES.md).
        spec.visual.quality.shadowsize = 0
        spec.visual.quality.offsamples = 0
        spec.visual.quality.numslices = 12
        spec.visual.quality.numstacks = 6
    spec.visual.global_.offwidth = max(offscreen_size[0], 640)
    spec.visual.global_.offheight = max(offscreen_size[1], 480)
    extent_m = float(np.max(layout.terrain.size_xy_m))
    spec.stat.extent = extent_m
    # MuJoCo's clipping planes are fractions of the extent: set from the cameras, not the
    # scene (1 % of a 56 m orchard put the near plane 0.56 m out, and the ground in front
    # of a camera 0.28 m up was clipped to sky).
    spec.visual.map.znear = NEAR_PLANE_M / extent_m
    spec.visual.map.zfar = FAR_PLANE_M / extent_m
    _add_lighting(spec, layout, render_profile)
    _add_ground(spec, layout)
    if static is None:
        static = static_primitives(layout)
    if np.any(static.category == GeomCategory.TAG):
        _add_tag_assets(spec, layout)
    _add_static(spec, static, textured_tags=True)
    if course is not None:
        course.add_to_spec(spec, RGBA[GeomCategory.OBSTACLE])

    if start_xy_yaw is None:
        lane = layout.lanes[0]
        x0, y0 = lane.points_xy_m[0]
        start_xy_yaw = (float(x0), float(y0), float(lane.heading_rad[0]))
    x, y, yaw = start_xy_yaw
    z = float(layout.terrain.height_at(np.array([x, y]))) + RIDE_HEIGHT_M + 0.01
    robot_spec = mujoco.MjSpec.from_file(str(robot_xml_path()))
    frame = spec.worldbody.add_frame(pos=[x, y, z], quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    frame.attach_body(robot_spec.body("base_link"), ROBOT_PREFIX, "")
    return spec


def build_model(
    layout: OrchardLayout,
    robot: RobotConfig | None = None,
    start_xy_yaw: tuple[float, float, float] | None = None,
    physics_step_s: float = 0.002,
    render_profile: str = "fast",
    offscreen_size: tuple[int, int] = (1280, 720),
    course: ObstacleCourse | None = None,
    static: Primitives | None = None,
) -> mujoco.MjModel:
    """Compile the orchard with the Scout standing in it.

    Args:
        layout: The orchard.
        robot: The robot section of the scenario (limits are applied by the drive).
        start_xy_yaw: Where the robot starts (world x, y in metres, yaw in radians); by
            default at the start of alley 0, facing along it.
        physics_step_s: MuJoCo timestep.
        render_profile: ``fast`` (coarse tessellation, no anti-aliasing or shadows) or
            ``quality`` (MuJoCo's defaults, sun shadows).
        offscreen_size: Largest (width, height) a camera will render at.
        course: Moving obstacles: one mocap body each (:mod:`orchard_sim.world.obstacles`).
        static: The static geoms to hold (default: the whole orchard's); a tiled orchard's
            physics holds those around the robot (:mod:`orchard_sim.world.tiling`).

    Returns:
        The compiled model. Geom names encode their category (see :data:`GEOM_PREFIX`).
    """
    model = build_spec(
        layout, robot, start_xy_yaw, physics_step_s, render_profile, offscreen_size, course, static
    ).compile()
    if course is not None:
        course.bind(model)
    return model


def pose_like(model: mujoco.MjModel, data: mujoco.MjData, source: mujoco.MjData) -> None:
    """Bring ``data`` (of ``model``) to the robot's and movers' poses in ``source``, now.

    For rendering: ``source`` may be another model's data with the same bodies and joints
    (a tiled orchard's physics window); positions, cameras and lights are computed from
    ``source``'s current ``qpos`` (``mj_step`` leaves its own one step old).
    """
    if data is not source:
        data.qpos[:] = source.qpos
        data.mocap_pos[:] = source.mocap_pos
        data.mocap_quat[:] = source.mocap_quat
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)


def geom_categories(model: mujoco.MjModel) -> np.ndarray:
    """:class:`GeomCategory` of every geom of a model built by :func:`build_model`."""
    by_prefix = {prefix: category for category, prefix in GEOM_PREFIX.items()}
    by_prefix[MOVER_PREFIX] = GeomCategory.OBSTACLE
    out = np.empty(model.ngeom, dtype=int)
    for i in range(model.ngeom):
        name = model.geom(i).name
        if name.startswith(ROBOT_PREFIX):
            out[i] = GeomCategory.ROBOT
        else:
            out[i] = by_prefix[name.split("_", 1)[0]]
    return out


def hard_geom_kinds(
    model: mujoco.MjModel, layout: OrchardLayout, course: ObstacleCourse | None = None
) -> dict[int, str]:
    """What each geom the robot can collide with is: ``tree``, ``post`` or the obstacle's kind.

    For counting collisions by kind (:attr:`orchard_sim.sim.loop.Simulation.collisions_by_kind`).
    """
    categories = geom_categories(model)
    kinds: dict[int, str] = {}
    for geom in np.flatnonzero(np.isin(categories, list(COLLIDES))):
        category = GeomCategory(int(categories[geom]))
        name = model.geom(int(geom)).name
        if category == GeomCategory.TREE:
            kinds[int(geom)] = "tree"
        elif category == GeomCategory.POST:
            kinds[int(geom)] = "post"
        elif name.startswith(f"{MOVER_PREFIX}_"):
            assert course is not None
            kinds[int(geom)] = course.movers[int(name.split("_")[1])].kind
        else:
            kinds[int(geom)] = layout.obstacles[int(name.split("_")[1])].kind
    return kinds


def export_mjcf(model_spec: mujoco.MjSpec, path: str | Path) -> None:
    """Write the model as MJCF XML, atomically (temporary file, then rename).

    MJCF cannot hold in-memory textures, so the tag images are written as PNG files into a
    folder beside the XML (``<name>_textures/``) that the XML refers to.
    """
    path = Path(path)
    spec = model_spec.copy()
    texture_dir = path.with_name(f"{path.stem}_textures")
    for texture in spec.textures:
        if len(texture.data) == 0:
            continue
        texture_dir.mkdir(exist_ok=True)
        image = np.frombuffer(bytes(texture.data), np.uint8).reshape(
            texture.height, texture.width, texture.nchannel
        )
        png = texture_dir / f"{texture.name}.png"
        cv2.imwrite(str(png), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        texture.data = b""
        texture.file = str(png.relative_to(path.parent))
        texture.width = texture.height = 0
        texture.nchannel = 3
    spec.texturedir = ""
    spec.modelfiledir = str(path.parent.resolve())  # resolves the relative texture paths
    with atomic_file(path) as tmp:
        tmp.write_text(spec.to_xml())
