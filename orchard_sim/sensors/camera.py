"""An RGB camera rendered headless by MuJoCo (EGL), with cheap rendering by default.

It sits at one of the Scout's camera mounts (``sensors.camera.mount``): ``front``, or ``left``
/ ``right`` looking square across the alley at the tags of the row beside the robot.

Rendering costs geometry, not pixels (NOTES.md): the ``fast`` profile compiles coarse
tessellation without anti-aliasing or shadows (see ``world/build.py``) and, per frame, hides
static geoms beyond ``cull_distance_m`` or outside the view cone (alpha 0 makes MuJoCo skip
them). Frames in which no tag can be decoded are not rendered at all: no tag in the field of
view, facing the camera, within ``tag_detection_range_m`` and spanning ``min_tag_pixels``
across once foreshortened. The sensor then returns no frame, which for a tag-based navigation
stack is the same as a frame without usable tags.

Under field realism (``realism.camera``) every frame is rendered (a real camera cannot know
where the tags are), at the physics instant it is stamped with, and then made what a real
camera gives: the rendered pinhole image is resampled through the lens's Brown-Conrady
distortion (``cv2.remap`` on maps built once), veiled by the sun's glare when the camera
looks towards it, blurred along the image's horizontal motion while the robot turns within
the exposure, scaled by the exposure auto exposure chose from the frames before (a dark
scene gets a long exposure, more blur), saturated, and given read and shot noise. The frame
carries the intrinsics the robot believes (its calibration: the distortion, focal lengths off
by a small calibration error).

A frame is made on a worker thread of the camera's own, which holds the renderer (its EGL
context is current there): :meth:`Camera.begin` copies the scene at the frame's instant and
hands it over; the worker rasterises and develops it (MuJoCo, OpenCV and NumPy release the
GIL) while the LiDAR casts and the nav stack registers the scan before it, and the frame is
waited for only when its consumer reads it (:class:`~orchard_sim.sim.scheduler.Later`).
Frames are made in order on the one thread, so they are the same, to the bit, as made in
line. The float buffers of the field pipeline are kept from frame to frame (a fresh 11 MB
array per pass costs page faults, and a transparent-huge-page compaction stall now and then).
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import Future, ThreadPoolExecutor

import cv2
import mujoco
import numpy as np

from nav_stack.geometry import matrix_to_quat, quat_to_matrix, unit_quat
from nav_stack.messages import CameraFrame, CameraIntrinsics, Extrinsics
from orchard_sim.config import CameraConfig, CameraErrorSourceConfig
from orchard_sim.robot.scout import ROBOT_PREFIX
from orchard_sim.seeding import robot_rng
from orchard_sim.sensors.base import SensorBase, SensorContext
from orchard_sim.sim.scheduler import Later
from orchard_sim.world.build import TAG_HALF_THICKNESS_M, geom_categories, pose_like, towards_sun
from orchard_sim.world.geometry import GeomCategory
from orchard_sim.world.layout import OrchardLayout
from orchard_sim.world.tags import black_square_corners_m

# MuJoCo's camera frame looks along -z with +y up; OpenCV's optical frame looks along +z with
# +y down: the same x axis, y and z flipped.
MUJOCO_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])

SUN_RADIUS_DEG = 0.27
"""Angular radius of the sun's disk."""


def intrinsics_for(cfg: CameraConfig) -> CameraIntrinsics:
    """Pinhole intrinsics of MuJoCo's perspective camera (square pixels, centred)."""
    fy = 0.5 * cfg.height_px / np.tan(0.5 * np.radians(cfg.fovy_deg))
    return CameraIntrinsics(
        cfg.width_px, cfg.height_px, fy, fy, 0.5 * (cfg.width_px - 1), 0.5 * (cfg.height_px - 1)
    )


class Camera(SensorBase):
    """The Scout's camera at the mount ``cfg.mount`` (MJCF camera ``<mount>_camera``).

    Args:
        cfg: Camera section of the scenario.
        model: The compiled orchard (its offscreen buffer must hold the resolution): the
            simulation's model, or in a tiled orchard a model of the whole block that the
            camera renders (its robot put where the simulation's is before each frame).
        data: The simulation's data, or the whole block model's own.
        layout: The orchard (tag poses, to skip frames without tags).
        field: The field error sources (``realism.camera``), or None for the ideal camera.
        serial: The robot's serial (fixes its calibration error).
    """

    name = "camera"

    def __init__(
        self,
        cfg: CameraConfig,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        layout: OrchardLayout,
        field: CameraErrorSourceConfig | None = None,
        serial: int = 0,
    ) -> None:
        self.cfg = cfg
        self.field = field
        self.rate_hz = cfg.rate_hz
        self.latency_s = cfg.latency_s
        self.model = model
        self._data = data
        self.camera_id = model.camera(f"{ROBOT_PREFIX}{cfg.mount}_camera").id
        model.cam_fovy[self.camera_id] = cfg.fovy_deg
        # The renderer is made, used and closed on the worker thread (its GL context is
        # current there), where frames are made; a helper takes half a field frame's work.
        self._worker: ThreadPoolExecutor | None = ThreadPoolExecutor(1, thread_name_prefix="camera")
        self._helper = ThreadPoolExecutor(1, thread_name_prefix="camera-helper")
        self.renderer = self._worker.submit(
            mujoco.Renderer, model, cfg.height_px, cfg.width_px
        ).result()
        self._rgb = np.empty((cfg.height_px, cfg.width_px, 3), np.uint8)
        self._begun: tuple[float, Future | None] | None = None  # the frame begun: stamp, making
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = 1  # groups 3-5 (canopy, trellis, tags) are hidden by default
        self.intrinsics = intrinsics_for(cfg)
        self._tan_half_v = np.tan(0.5 * np.radians(cfg.fovy_deg))
        self._tan_half_h = self._tan_half_v * cfg.width_px / cfg.height_px
        categories = geom_categories(model)
        # World-body geoms only: moving obstacles (mocap bodies) are few and never culled.
        self._static = np.flatnonzero(
            (categories != GeomCategory.ROBOT)
            & (categories != GeomCategory.GROUND)
            & (model.geom_bodyid == 0)
        )
        self._static_pos = model.geom_pos[self._static].copy()
        self._static_radius = model.geom_rbound[self._static].copy()
        self._alpha = model.geom_rgba[self._static, 3].copy()
        self._tag_centre = layout.tags.centre_xyz_m
        self._tag_size_m = layout.tags.size_m
        self._tag_normal = np.column_stack(
            [layout.tags.normal_xy, np.zeros(len(layout.tags.tag_id))]
        )
        body_pos = model.cam_pos[self.camera_id]
        body_rot = quat_to_matrix(unit_quat(model.cam_quat[self.camera_id])) @ MUJOCO_TO_OPTICAL
        self.extrinsics = Extrinsics(body_pos.copy(), matrix_to_quat(body_rot))
        self.true_extrinsics = self.extrinsics
        """The optical frame's true mount (``extrinsics`` becomes the robot's belief)."""
        self.rendered = 0
        self.skipped = 0
        self._root_dof = int(model.joint(f"{ROBOT_PREFIX}root").dofadr[0])
        self.true_intrinsics = self.intrinsics
        if field is not None:
            self.true_intrinsics = dataclasses.replace(self.intrinsics, distortion=field.distortion)
            scale = 1.0 + field.focal_error_sd * robot_rng(serial, "camera").standard_normal(2)
            self.intrinsics = dataclasses.replace(
                self.true_intrinsics,
                fx_px=float(self.true_intrinsics.fx_px * scale[0]),
                fy_px=float(self.true_intrinsics.fy_px * scale[1]),
            )
            self._lens_maps = lens_maps(self.true_intrinsics)
            self._pixel_rays = pixel_rays(self.true_intrinsics)
            self._towards_sun = towards_sun(layout.config.lighting)
            self._sun_intensity = layout.config.lighting.intensity
            self.exposure_s = field.exposure_s
            self._buffers = FrameBuffers(cfg.height_px, cfg.width_px)

    def reset(self, rng: np.random.Generator) -> None:
        """Nothing random at power-on; auto exposure starts from ``exposure_s``."""
        assert self._worker is not None, "the camera is closed"
        self._worker.submit(int).result()  # the frames begun before are made (in order)
        self._begun = None
        self.rendered = 0
        self.skipped = 0
        if self.field is not None:
            self.exposure_s = self.field.exposure_s

    def close(self) -> None:
        """Release the EGL context (it can crash at interpreter exit otherwise) and the thread."""
        if self._worker is None:
            return
        self._worker.submit(self.renderer.close).result()
        self._worker.shutdown()
        self._worker = None
        self._helper.shutdown()

    def _camera_pose(self, state: SensorContext) -> tuple[np.ndarray, np.ndarray]:
        # mj_step leaves positions one step old; bring cameras up to the current state (in a
        # tiled orchard, on the whole block's model and data).
        data = self._data
        pose_like(self.model, data, state.data)
        position = data.cam_xpos[self.camera_id].copy()
        rotation = data.cam_xmat[self.camera_id].reshape(3, 3) @ MUJOCO_TO_OPTICAL
        return position, rotation

    def _in_view(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        points: np.ndarray,
        radius: np.ndarray | float,
        max_range: float,
    ) -> np.ndarray:
        local = (points - position) @ rotation  # optical frame: z forward
        z = local[:, 2]
        margin = radius / np.maximum(z, 1e-6)
        near = np.linalg.norm(local, axis=1) < max_range + radius
        return (
            near
            & (z > -radius)
            & (np.abs(local[:, 0]) / np.maximum(z, 1e-6) < self._tan_half_h + margin)
            & (np.abs(local[:, 1]) / np.maximum(z, 1e-6) < self._tan_half_v + margin)
        )

    def tags_in_view(self, position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Indices of tags within range, in the field of view, facing the camera and readable.

        Readable: spanning ``min_tag_pixels`` across once foreshortened (the edge times the
        cosine of the angle between the line of sight and the tag's normal, over the range,
        in pixels).
        """
        towards = position - self._tag_centre
        range_m = np.maximum(np.linalg.norm(towards, axis=1), 1e-9)
        cos_view = np.einsum("ij,ij->i", self._tag_normal, towards) / range_m
        span_px = self.true_intrinsics.fx_px * self._tag_size_m * cos_view / range_m
        visible = self._in_view(
            position, rotation, self._tag_centre, 0.0, self.cfg.tag_detection_range_m
        )
        # A positive span is a tag facing the camera (min_tag_pixels is positive).
        return np.flatnonzero((span_px >= self.cfg.min_tag_pixels) & visible)

    def begin(self, state: SensorContext, rng: np.random.Generator) -> None:
        """Start the frame of ``state``'s instant on the worker thread.

        The suite calls this at the start of the physics step the frame is due in, so that
        the worker renders and develops it while the other sensors sample and the nav stack
        takes the readings delivered before it; :meth:`measure_later` hands it over.
        """
        self._begun = (state.stamp_s, self._start(state, rng))

    def measure_later(self, state: SensorContext, rng: np.random.Generator) -> Later | None:
        """The frame at ``state.stamp_s`` as it is being made, or None (:meth:`measure`)."""
        if self._begun is None or self._begun[0] != state.stamp_s:
            self.begin(state, rng)
        assert self._begun is not None
        making = self._begun[1]
        self._begun = None
        return None if making is None else Later(making.result)

    def measure(self, state: SensorContext, rng: np.random.Generator) -> CameraFrame | None:
        """The image at ``state.stamp_s``, or None when no tag can be in view (ideal camera)."""
        later = self.measure_later(state, rng)
        return None if later is None else later.result()

    def _start(self, state: SensorContext, rng: np.random.Generator) -> Future | None:
        position, rotation = self._camera_pose(state)
        if (
            self.field is None
            and len(self._tag_centre)
            and len(self.tags_in_view(position, rotation)) == 0
        ):
            self.skipped += 1
            return None
        if self.cfg.render_profile == "fast":
            shown = self._in_view(
                position, rotation, self._static_pos, self._static_radius, self.cfg.cull_distance_m
            )
            self.model.geom_rgba[self._static, 3] = np.where(shown, self._alpha, 0.0)
        # The scene is a copy: the worker renders it while the simulation goes on.
        self.renderer.update_scene(self._data, camera=self.camera_id, scene_option=self.option)
        if self.cfg.render_profile == "fast":
            self.model.geom_rgba[self._static, 3] = self._alpha
        self.rendered += 1
        assert self._worker is not None, "the camera is closed"
        if self.field is None:
            return self._worker.submit(self._develop, state.stamp_s, rotation, 0.0, rng)
        yaw_rate = float(state.data.qvel[self._root_dof + 5])  # body z of the free joint
        # The frame shows the physics state now: that instant is its stamp.
        return self._worker.submit(self._develop, state.time_s, rotation, yaw_rate, rng)

    def _develop(
        self,
        stamp_s: float,
        rotation: np.ndarray,
        yaw_rate_radps: float,
        rng: np.random.Generator,
    ) -> CameraFrame:
        """Render the scene and make the frame (on the worker thread, frames in order)."""
        image = self.renderer.render(out=self._rgb)
        if self.field is None:
            return CameraFrame(stamp_s, image.copy(), self.intrinsics, self.extrinsics)
        glare = sun_glare_dn(
            self._pixel_rays,
            self._towards_sun @ rotation,
            self._sun_intensity,
            self.field.lens_glare_coefficient,
        )
        image = self.field_image(image, yaw_rate_radps, rng, glare)
        if self.field.auto_exposure:  # the next frame's exposure: frames are made in order
            self.exposure_s = next_exposure(self.exposure_s, float(image.mean()), self.field)
        return CameraFrame(stamp_s, image, self.intrinsics, self.extrinsics)

    def field_image(
        self,
        image: np.ndarray,
        yaw_rate_radps: float,
        rng: np.random.Generator,
        glare_dn: np.ndarray | None = None,
    ) -> np.ndarray:
        """A rendered pinhole image as the field camera gives it at today's exposure (new)."""
        assert self.field is not None
        return field_image(
            image,
            self._lens_maps,
            self.true_intrinsics.fx_px,
            yaw_rate_radps,
            self.field,
            rng,
            self.exposure_s,
            glare_dn,
            buffers=self._buffers,
            helper=self._helper,
        )


class FrameBuffers:
    """The float32 buffers of one field frame (H, W, 3), kept from frame to frame."""

    def __init__(self, height_px: int, width_px: int) -> None:
        shape = (height_px, width_px, 3)
        self.light = np.empty(shape, np.float32)
        self.signal = np.empty(shape, np.float32)
        self.sigma = np.empty(shape, np.float32)
        self.noise = np.empty(shape, np.float32)


def field_image(
    image: np.ndarray,
    maps: tuple[np.ndarray, np.ndarray],
    fx_px: float,
    yaw_rate_radps: float,
    field: CameraErrorSourceConfig,
    rng: np.random.Generator,
    exposure_s: float | None = None,
    glare_dn: np.ndarray | None = None,
    *,
    buffers: FrameBuffers | None = None,
    helper: ThreadPoolExecutor | None = None,
) -> np.ndarray:
    """A pinhole image as the field camera gives it (a new uint8 array like the input).

    The rendered image is linear light at ``field.exposure_s``; ``glare_dn`` (H, W), at that
    exposure too, is added to every channel (:func:`sun_glare_dn`). Through the lens (``maps``
    of :func:`lens_maps`), blurred horizontally by the turn within ``exposure_s`` (default
    ``field.exposure_s``), scaled by it, saturated at 255, with read and shot noise (one
    draw of ``rng`` seeds the frame's). ``buffers`` (reused from frame to frame) are made
    when not given; a ``helper`` thread draws the noise meanwhile and develops half the rows
    (the same image, to the bit).
    """
    exposure_s = field.exposure_s if exposure_s is None else exposure_s
    height, width = image.shape[:2]
    if buffers is None:
        buffers = FrameBuffers(height, width)
    light, signal, sigma, noise = buffers.light, buffers.signal, buffers.sigma, buffers.noise
    seed = int(rng.integers(0, 2**31 - 1))  # the frame's noise: one draw of the stream
    out = np.empty(image.shape, np.uint8)
    blur_px = abs(yaw_rate_radps) * exposure_s * fx_px

    top, bottom = slice(0, height // 2), slice(height // 2, None)

    def draw_noise(rows: slice) -> None:
        # OpenCV's generator is per thread: seeded where it draws, the top rows first (the
        # frame's noise is the same stream in one call or in two).
        if rows.start == 0:
            cv2.setRNGSeed(seed)
        cv2.randn(noise[rows].reshape(len(noise[rows]), -1), np.zeros(1), np.ones(1))

    def develop(rows: slice) -> None:
        band, sd, noisy = signal[rows], sigma[rows], noise[rows]
        np.multiply(band, np.float32(exposure_s / field.exposure_s), out=band)
        np.minimum(band, np.float32(255.0), out=band)
        np.multiply(band, np.float32(field.shot_noise_dn2_per_dn), out=sd)
        sd += np.float32(field.read_noise_dn**2)
        np.sqrt(sd, out=sd)
        noisy *= sd
        noisy += band
        np.maximum(noisy, np.float32(0.0), out=noisy)
        cv2.convertScaleAbs(noisy, dst=out[rows])  # rounded to the nearest, saturated at 255

    # The helper, if any, draws the noise (top rows, then bottom rows) while this thread
    # lights and resamples the image; then each develops a half.
    drawn = [helper.submit(draw_noise, rows) for rows in (top, bottom)] if helper else []
    if not drawn:
        draw_noise(top)
        draw_noise(bottom)
    np.copyto(light, image, casting="unsafe")
    if glare_dn is not None:
        light += glare_dn[..., None]
    cv2.remap(
        light, maps[0], maps[1], cv2.INTER_LINEAR, dst=signal, borderMode=cv2.BORDER_REPLICATE
    )
    if blur_px >= 1.0:  # on the whole image: OpenCV picks its method by the image's size
        length = round(blur_px)
        kernel = np.full((1, length), 1.0 / length, np.float32)
        np.copyto(signal, cv2.filter2D(signal, -1, kernel, borderType=cv2.BORDER_REPLICATE))
    if helper is None:
        develop(slice(None))
        return out
    lower = helper.submit(develop, bottom)
    drawn[0].result()
    develop(top)
    lower.result()
    return out


def next_exposure(exposure_s: float, mean_dn: float, field: CameraErrorSourceConfig) -> float:
    """Auto exposure's next exposure from the last frame's mean level.

    A step of ``auto_exposure_rate`` of the log-error towards the set-point, within the
    sensor's limits.
    """
    ratio = field.auto_exposure_target_dn / max(mean_dn, 1.0)
    step = exposure_s * ratio**field.auto_exposure_rate
    return float(np.clip(step, field.min_exposure_s, field.max_exposure_s))


def pixel_rays(intrinsics: CameraIntrinsics) -> np.ndarray:
    """Unit ray (H, W, 3) of each pixel of the pinhole image, optical frame (z forward)."""
    w, h = intrinsics.width_px, intrinsics.height_px
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    rays = np.stack(
        [
            (u - intrinsics.cx_px) / intrinsics.fx_px,
            (v - intrinsics.cy_px) / intrinsics.fy_px,
            np.ones_like(u),
        ],
        -1,
    )
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def sun_glare_dn(
    rays_optical: np.ndarray,
    towards_sun_optical: np.ndarray,
    sun_intensity: float,
    glare_coefficient: float,
) -> np.ndarray | None:
    """Veiling glare (H, W) in DN at the reference exposure, or None with the sun behind.

    ``k E / theta**2`` at ``theta`` degrees from the sun (Stiles-Holladay; ``theta**2`` as the
    squared chord ``2 (1 - cos theta)``, exact near the sun where the glare matters), relative
    to a white surface facing the sun (luminance ``E / pi``, rendered at 255 x the sun's
    intensity), with ``E`` the sun's illuminance on the lens (cosine of its angle to the
    axis). Within the sun's disk it saturates.
    """
    cos_axis = float(towards_sun_optical[2])
    if glare_coefficient <= 0.0 or sun_intensity <= 0.0 or cos_axis <= 0.0:
        return None
    cos_pixel = rays_optical @ towards_sun_optical.astype(np.float32)
    theta2_deg2 = np.float32(np.degrees(1.0) ** 2) * 2.0 * (1.0 - cos_pixel)
    scale = 255.0 * sun_intensity * np.pi * glare_coefficient * cos_axis
    return np.float32(scale) / np.maximum(theta2_deg2, np.float32(SUN_RADIUS_DEG**2))


def lens_maps(intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """For each pixel of the distorted image, where it falls in the pinhole image (remap maps).

    A distorted pixel is undistorted through the lens model (``cv2.undistortPoints``) and
    projected back with the same camera matrix.
    """
    w, h = intrinsics.width_px, intrinsics.height_px
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pixels = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    k = intrinsics.matrix()
    undistorted = cv2.undistortPoints(
        pixels,
        k,
        np.asarray(intrinsics.distortion, dtype=float),
        P=k,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-6),
    ).reshape(h, w, 2)
    return undistorted[..., 0].astype(np.float32), undistorted[..., 1].astype(np.float32)


def true_tag_corners_px(
    layout: OrchardLayout,
    tag_index: int,
    data: mujoco.MjData,
    camera_id: int,
    intrinsics: CameraIntrinsics,
) -> np.ndarray:
    """(4, 2) where tag ``tag_index``'s black-square corners project in a camera's image.

    The truth a detector's corners are held to (benchmarks, tests): the tag's printed face
    and the camera's pose as they are in ``data``, through ``intrinsics`` (the true ones, or
    the believed ones to see the calibration's share), in OpenCV's pixel convention (pixel
    centres at whole numbers), top-left, top-right, bottom-right, bottom-left as read.
    """
    tags = layout.tags
    normal = np.array([*tags.normal_xy[tag_index], 0.0])
    face = tags.centre_xyz_m[tag_index] + TAG_HALF_THICKNESS_M * normal
    world = black_square_corners_m(face, normal[:2], tags.size_m)
    rotation = data.cam_xmat[camera_id].reshape(3, 3) @ MUJOCO_TO_OPTICAL  # optical -> world
    rvec, _ = cv2.Rodrigues(rotation.T)
    tvec = -rotation.T @ data.cam_xpos[camera_id]
    distortion = np.asarray(intrinsics.distortion, dtype=float)
    projected, _ = cv2.projectPoints(world, rvec, tvec, intrinsics.matrix(), distortion)
    return projected.reshape(4, 2)
