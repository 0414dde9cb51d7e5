"""Camera: rendered AprilTags are detected with the right id and pose; frames without tags
are skipped; leaves in front of a tag defeat detection only when they hide enough of it."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import cv2
import mujoco
import numpy as np
import pytest

from nav_stack.messages import CameraFrame
from nav_stack.perception.apriltag import AprilTagDetector
from orchard_sim.config import Scenario
from orchard_sim.harness import tag_stability
from orchard_sim.sensors.base import SensorContext
from orchard_sim.sensors.camera import MUJOCO_TO_OPTICAL, Camera, true_tag_corners_px
from orchard_sim.world.build import TAG_HALF_THICKNESS_M, build_model
from orchard_sim.world.layout import generate_layout
from tests.reference_apriltag import reference_detections

CAMERA_AHEAD_OF_BASE_M = 0.47


def camera_facing_tag(
    distance_m: float,
    tags: dict | None = None,
    render_profile: str = "fast",
    lateral_m: float = 0.0,
    lighting: dict | None = None,
):
    scenario = Scenario.model_validate(
        {
            "orchard": {
                "n_rows": 3,
                "trees_per_row": 8,
                "canopy": {"start_height_m": 1.9},
                "lighting": lighting or {},
                "tags": tags or {},
            },
            "sensors": {"camera": {"enabled": True, "render_profile": render_profile}},
        }
    )
    layout = generate_layout(scenario.orchard, np.random.default_rng(0))
    t = layout.tags
    # A tag on row 1 that faces alley 0 (normal -y).
    index = int(
        np.flatnonzero((t.normal_xy[:, 1] < -0.5) & (np.abs(t.centre_xyz_m[:, 1] - 6.0) < 0.2))[1]
    )
    centre = t.centre_xyz_m[index]
    start = (centre[0] + lateral_m, centre[1] - distance_m - CAMERA_AHEAD_OF_BASE_M, np.pi / 2)
    camera, context = camera_at(scenario, layout, start)
    return camera, context, layout, index


@contextlib.contextmanager
def frame_of_tag(distance_m: float) -> Iterator[tuple[CameraFrame, object, int]]:
    """A frame from the camera facing a tag ``distance_m`` away: (frame, layout, tag id)."""
    camera, context, layout, index = camera_facing_tag(distance_m)
    try:
        frame = camera.measure(context, np.random.default_rng(0))
        assert frame is not None
        yield frame, layout, int(layout.tags.tag_id[index])
    finally:
        camera.close()


def camera_at(scenario: Scenario, layout, start_xy_yaw: tuple) -> tuple[Camera, SensorContext]:
    """The scenario's (ideal) camera on the robot standing at ``start_xy_yaw``."""
    profile = scenario.sensors.camera.render_profile
    model = build_model(layout, scenario.robot, start_xy_yaw, render_profile=profile)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    context = SensorContext(model, data, 0.002)
    context.reset(0.0)
    return Camera(scenario.sensors.camera, model, data, layout), context


@pytest.mark.parametrize("render_profile", ["fast", "quality"])
def test_a_tag_at_2_m_is_detected_with_its_id_and_pose(render_profile: str) -> None:
    camera, context, layout, index = camera_facing_tag(2.0, render_profile=render_profile)
    try:
        frame = camera.measure(context, np.random.default_rng(0))
        assert frame is not None and frame.image_rgb.shape == (720, 1280, 3)
        detections = AprilTagDetector(layout.tags.size_m).detect(frame)
        by_id = {d.tag_id: d for d in detections}
        tag_id = int(layout.tags.tag_id[index])
        assert tag_id in by_id
        data, cam = context.data, camera.camera_id
        position = data.cam_xpos[cam]
        rotation = data.cam_xmat[cam].reshape(3, 3) @ MUJOCO_TO_OPTICAL
        normal = np.array([*layout.tags.normal_xy[index], 0.0])
        face = layout.tags.centre_xyz_m[index] + TAG_HALF_THICKNESS_M * normal
        truth = rotation.T @ (face - position)
        error = np.linalg.norm(by_id[tag_id].position_m - truth)
        # A few millimetres at 2 m (measured 2.8 mm with AprilTag corner refinement); in the
        # quality profile the tag stands in the canopy's shadow and gets sub-pixel corners.
        assert error < (0.005 if render_profile == "fast" else 0.015)
        # The tag faces the camera: its z axis points back along the optical axis.
        assert by_id[tag_id].rotation[2, 2] < -0.99
    finally:
        camera.close()


def test_the_reference_apriltag_library_reads_the_rendered_tag_as_the_detector_does() -> None:
    # A user's AprilTag library on the same frame: the same id, and the same corners in the same
    # order (OpenCV's dictionary is the reference layout turned 180 degrees; read the way OpenCV
    # draws its tags, the first corner would be the opposite one, ~100 px away).
    with frame_of_tag(2.0) as (frame, layout, tag_id):
        ours = {d.tag_id: d for d in AprilTagDetector(layout.tags.size_m).detect(frame)}
        theirs = reference_detections(cv2.cvtColor(frame.image_rgb, cv2.COLOR_RGB2GRAY))
        assert tag_id in ours and tag_id in theirs
        corrected_bits, corners_px = theirs[tag_id]
        assert corrected_bits == 0
        # Corner by corner within a pixel and a half (the detector's corners are the
        # library's, read on a crop around the tag: 0.15 px apart here; OpenCV's own were
        # 0.57-0.78 px apart).
        assert np.abs(ours[tag_id].corners_px - corners_px).max() < 1.5
        # Read upright: the tag's y axis is the world's up, -y in the level camera's frame.
        assert ours[tag_id].rotation[1, 1] < -0.99


@pytest.mark.parametrize(("distance_m", "lateral_m"), [(1.5, 0.2), (2.0, 0.0), (3.0, -0.4)])
def test_corners_are_placed_to_a_third_of_a_pixel(distance_m: float, lateral_m: float) -> None:
    # With corner_refinement="reference" (the default) the AprilTag library's edge fit places
    # the corners of the tags OpenCV finds (0.09-0.28 px from the projected true corners here);
    # OpenCV's own AprilTag refinement (corner_refinement="opencv") 0.53-1.24 px (whole
    # pixels, shifted into the square).
    camera, context, layout, index = camera_facing_tag(distance_m, lateral_m=lateral_m)
    try:
        frame = camera.measure(context, np.random.default_rng(0))
        assert frame is not None
        truth = true_tag_corners_px(layout, index, context.data, camera.camera_id, frame.intrinsics)
        tag_id = int(layout.tags.tag_id[index])
        errors_px = {}
        for refinement in ("reference", "opencv"):
            detector = AprilTagDetector(layout.tags.size_m, corner_refinement=refinement)
            found = {d.tag_id: d for d in detector.detect(frame)}[tag_id]
            errors_px[refinement] = np.linalg.norm(found.corners_px - truth, axis=1)
            if refinement == "reference":
                assert found.corner_method == "reference"
        assert errors_px["reference"].max() < 0.35, errors_px
        assert errors_px["opencv"].mean() > 2 * errors_px["reference"].mean(), errors_px
    finally:
        camera.close()


def test_frames_without_a_tag_in_view_are_not_rendered() -> None:
    camera, context, _, _ = camera_facing_tag(2.0)
    try:
        # Turn the robot to face along the alley into the open headland, away from all tags.
        qpos = context.data.qpos
        qpos[0], qpos[1] = -30.0, 3.0
        qpos[3:7] = [np.cos(np.pi / 2), 0.0, 0.0, np.sin(np.pi / 2)]  # facing -x
        mujoco.mj_forward(context.model, context.data)
        assert camera.measure(context, np.random.default_rng(0)) is None
        assert camera.skipped == 1 and camera.rendered == 0
    finally:
        camera.close()


# Leaves over the white margin (10 % of the plate) leave the tag readable; leaves across the
# black border defeat OpenCV's detector.
@pytest.mark.parametrize(("occlusion", "detected"), [(0.0, True), (0.06, True), (0.3, False)])
def test_leaves_in_front_of_a_tag(occlusion: float, detected: bool) -> None:
    camera, context, layout, index = camera_facing_tag(2.0, {"occlusion_fraction": occlusion})
    try:
        frame = camera.measure(context, np.random.default_rng(0))
        ids = {d.tag_id for d in AprilTagDetector(layout.tags.size_m).detect(frame)}
        assert (int(layout.tags.tag_id[index]) in ids) == detected
    finally:
        camera.close()


def test_the_sun_lights_the_scene() -> None:
    brightness = []
    for intensity in (0.2, 1.0):
        camera, context, _, _ = camera_facing_tag(
            2.0, lighting={"intensity": intensity, "ambient": 0.1}
        )
        try:
            frame = camera.measure(context, np.random.default_rng(0))
            # The ground (lower third of the image) is lit by the sun plus a little ambient.
            brightness.append(frame.image_rgb[480:].mean())
        finally:
            camera.close()
    assert brightness[1] > 1.8 * brightness[0]


def camera_down_the_alley(mount: str) -> tuple[Camera, SensorContext, object]:
    """The robot in the middle of alley 0 (y = 3 m), heading +x, beside a tag of row 1."""
    scenario = Scenario.model_validate(
        {
            "orchard": {"n_rows": 3, "trees_per_row": 8, "canopy": {"start_height_m": 1.9}},
            "sensors": {"camera": {"enabled": True, "mount": mount}},
        }
    )
    layout = generate_layout(scenario.orchard, np.random.default_rng(0))
    t = layout.tags
    facing_alley_0 = np.flatnonzero(
        (t.normal_xy[:, 1] < -0.5) & (np.abs(t.centre_xyz_m[:, 1] - 6.0) < 0.2)
    )
    x = float(t.centre_xyz_m[facing_alley_0[1], 0])
    camera, context = camera_at(scenario, layout, (x, 3.0, 0.0))
    return camera, context, layout


def _tag_truth(
    camera: Camera, context: SensorContext, layout, tag_id: int
) -> tuple[np.ndarray, float]:
    """Where the face of tag ``tag_id`` truly is in the camera's optical frame, and the true
    cosine of the angle between the line of sight and the tag's normal."""
    position, rotation = camera._camera_pose(context)
    i = int(np.flatnonzero(layout.tags.tag_id == tag_id)[0])
    normal = np.array([*layout.tags.normal_xy[i], 0.0])
    face = layout.tags.centre_xyz_m[i] + TAG_HALF_THICKNESS_M * normal
    sight = position - face
    return rotation.T @ (face - position), float(normal @ sight / np.linalg.norm(sight))


def test_the_left_camera_reads_the_tag_beside_it_the_front_camera_only_oblique_ones() -> None:
    # Tags face the alley. The front camera reads only tags well ahead, seen more than 45 deg
    # off their normal; the left camera reads the tag beside it square on (the line of sight
    # within 10 deg of its normal), within a centimetre of the truth at about 2.8 m.
    rng = np.random.default_rng(0)
    front, context, layout = camera_down_the_alley("front")
    try:
        frame = front.measure(context, rng)
        assert frame is not None
        for d in AprilTagDetector(layout.tags.size_m).detect(frame):
            truth, cos_view = _tag_truth(front, context, layout, d.tag_id)
            assert cos_view < np.cos(np.radians(45.0))
            assert np.linalg.norm(truth) > 3.5
    finally:
        front.close()
    left, context, layout = camera_down_the_alley("left")
    try:
        frame = left.measure(context, rng)
        assert frame is not None
        detections = AprilTagDetector(layout.tags.size_m).detect(frame)
        seen = [(d, *_tag_truth(left, context, layout, d.tag_id)) for d in detections]
        square = [(d, truth) for d, truth, cos_view in seen if cos_view > np.cos(np.radians(10))]
        assert len(square) == 1
        detection, truth = square[0]
        assert 2.5 < np.linalg.norm(truth) < 3.0
        assert np.linalg.norm(detection.position_m - truth) < 0.01
    finally:
        left.close()


def test_a_detection_carries_a_covariance_that_grows_with_range_and_viewing_angle() -> None:
    # sigma_px^2 (J^T J)^-1 of the four corners. Measured (0.3 px): range sigma 2.9 mm at
    # 1 m, 11.8 mm at 2 m; across the line of sight 0.5 mm square on at 2 m, 6.0 mm seen
    # from 1 m to the side; the corners reproject within 0.01 px (the field camera's within
    # 0.3 px, its errors dominated by the calibration's 0.2 % focal error, which this
    # covariance does not hold).
    sigmas = {}
    for distance_m, lateral_m in ((1.0, 0.0), (2.0, 0.0), (2.0, 1.0)):
        camera, context, layout, index = camera_facing_tag(distance_m, lateral_m=lateral_m)
        try:
            frame = camera.measure(context, np.random.default_rng(0))
            found = {d.tag_id: d for d in AprilTagDetector(layout.tags.size_m).detect(frame)}
            detection = found[int(layout.tags.tag_id[index])]
            assert detection.covariance is not None
            assert detection.reprojection_px < 0.5
            sigmas[distance_m, lateral_m] = np.sqrt(np.diag(detection.covariance)[3:])
        finally:
            camera.close()
    assert sigmas[2.0, 0.0][2] > 2.0 * sigmas[1.0, 0.0][2]
    assert sigmas[2.0, 1.0][0] > 5.0 * sigmas[2.0, 0.0][0]


def test_the_near_plane_does_not_clip_the_ground_in_front() -> None:
    """The front camera, 0.28 m up: its bottom rows see the ground just ahead, not the sky.

    The depth MuJoCo renders at the bottom centre pixel is the ray's planar depth to the flat
    ground (with the scene's near plane, 1 % of a 56 m orchard, the ground nearer than
    0.56 m was clipped away and the sky showed through).
    """
    scenario = Scenario.model_validate(
        {
            "orchard": {"n_rows": 3, "trees_per_row": 14, "terrain": {"roughness_m": 0.0}},
            "sensors": {"camera": {"enabled": True}},
        }
    )
    layout = generate_layout(scenario.orchard, np.random.default_rng(0))
    # In the headland, facing away from the rows: nothing but ground ahead.
    camera, context = camera_at(scenario, layout, (-3.0, 3.0, np.pi))
    model, data = context.model, context.data
    mujoco.mj_step(model, data, nstep=500)  # settle on its wheels (1 s)
    cam = camera.camera_id
    height, width = 240, 320
    renderer = mujoco.Renderer(model, height, width)
    try:
        renderer.enable_depth_rendering()
        renderer.update_scene(data, camera=cam)
        depth = renderer.render()
    finally:
        renderer.close()
        camera.close()
    # The bottom centre pixel's ray, in the world (MuJoCo cameras look along their -z).
    tan_half = np.tan(0.5 * np.radians(model.cam_fovy[cam]))
    y_ndc = -(1.0 - 1.0 / height)  # the bottom row's centre
    ray_cam = np.array([0.0, y_ndc * tan_half, -1.0])
    rotation = data.cam_xmat[cam].reshape(3, 3)
    ray = rotation @ ray_cam
    origin = data.cam_xpos[cam]
    ground_z = float(layout.terrain.height_at(origin[None, :2])[0])
    assert origin[2] - ground_z < 0.35  # the camera is low
    t = (ground_z - origin[2]) / ray[2]  # ray_cam has unit depth: t is the planar depth
    assert 0.0 < t < 0.6
    assert float(depth[-1, width // 2]) == pytest.approx(t, rel=0.05)


@pytest.mark.parametrize("distance_m", [3.0, 5.5])
def test_a_far_tag_states_the_covariance_its_pose_errors_keep(distance_m: float) -> None:
    # tag_stability's distance test, two seeds, three views each: the detector's position
    # against the truth, over the covariance it states (NEES, 3 on average if right).
    # Under 24 px a side a tag's corners are stated noisier (corner_sd_px): with a flat
    # 0.3 px the mean NEES was 9.6 at 5.5 m (18 px a side, 0.17-0.28 m off, 8 cm stated).
    # Measured: 1.6 at 3 m, 3.2 at 5.5 m (0.14-0.15 m stated).
    rows = [
        tag_stability.measure(
            tag_stability.Condition("distance_m", distance_m, distance_m, 0.0, 0.8), seed
        )
        for seed in (0, 1)
    ]
    assert all(row["detected"] == row["frames"] for row in rows)
    assert np.mean([row["position_nees_mean"] for row in rows]) < 6.0


def test_a_read_under_the_decision_margin_is_not_taken() -> None:
    # The library's read carries its decision margin (measured 90 at 2 m square on); with a
    # threshold above it the corners come from OpenCV's refinement, stated at its noise.
    with frame_of_tag(2.0) as (frame, layout, tag_id):
        taken = {d.tag_id: d for d in AprilTagDetector(layout.tags.size_m).detect(frame)}
        strict = AprilTagDetector(layout.tags.size_m, min_decision_margin=200.0)
        refused = {d.tag_id: d for d in strict.detect(frame)}
    assert taken[tag_id].corner_method == "reference"
    assert 40.0 < taken[tag_id].decision_margin < 200.0
    assert refused[tag_id].corner_method == "opencv_apriltag"
    assert refused[tag_id].decision_margin == taken[tag_id].decision_margin
    assert strict.corner_sd_px(refused[tag_id]) > 3 * strict.corner_sd_px(taken[tag_id])
