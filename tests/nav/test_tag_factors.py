"""The tag sighting factor: its Jacobians are the derivatives of its error, and the error its
four corners share counts once, not four times."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from nav_stack.localization.lio_sam import tag_corners_in_world, tag_pose_in_world
from nav_stack.localization.tag_factors import sighting_factor, sighting_noise

CALIBRATION = gtsam.Cal3_S2(623.0, 623.0, 0.0, 640.0, 360.0)


def _scene() -> tuple[gtsam.Values, gtsam.Pose3, np.ndarray, np.ndarray]:
    """A keyframe, a left camera on the body, a tag 3 m to the left, its true corners."""
    body = gtsam.Pose3(gtsam.Rot3.Ypr(0.3, 0.02, -0.01), np.array([1.0, 2.0, 0.3]))
    motion = gtsam.Pose3(gtsam.Rot3.Ypr(0.02, 0.0, 0.0), np.array([0.5, 0.01, 0.0]))
    optical = np.column_stack([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])
    mount = gtsam.Pose3(gtsam.Rot3(optical), np.array([0.1, 0.2, 0.5]))
    camera = body.compose(motion).compose(mount)
    sight = camera.rotation().matrix()[:, 2]
    tag = tag_pose_in_world(camera.translation() + 3.0 * sight + [0.0, 0.0, 0.1], -sight[:2])
    local = tag_corners_in_world(gtsam.Pose3(), 0.16)
    pinhole = gtsam.PinholeCameraCal3_S2(camera, CALIBRATION)
    corners_px = np.array([pinhole.project(tag.transformFrom(c)) for c in local])
    values = gtsam.Values()
    values.insert(1, body)
    values.insert(2, mount)
    values.insert(3, tag)
    return values, motion, corners_px, local


def test_the_jacobians_are_the_derivatives_of_the_error() -> None:
    values, motion, corners_px, local = _scene()
    covariance = 0.09 * np.eye(8) + np.kron(np.ones((4, 4)), np.eye(2))
    noise = gtsam.noiseModel.Gaussian.Covariance(covariance)
    factor = sighting_factor(1, 2, 3, motion, corners_px + 0.4, local, CALIBRATION, noise)
    np.testing.assert_allclose(factor.unwhitenedError(values), -0.4, atol=1e-9)
    whitened, _ = factor.linearize(values).jacobian()
    numeric = []
    for key in (1, 2, 3):
        pose = values.atPose3(key)
        for axis in range(6):
            step = np.zeros(6)
            step[axis] = 1e-6
            ahead, behind = gtsam.Values(values), gtsam.Values(values)
            ahead.update(key, pose.retract(step))
            behind.update(key, pose.retract(-step))
            numeric.append((factor.unwhitenedError(ahead) - factor.unwhitenedError(behind)) / 2e-6)
    jacobian = np.linalg.solve(noise.R(), whitened)  # the factor's, unwhitened
    # Pixels per unit of the tangent (radians, metres): hundreds; central differences agree
    # to 1e-4 px.
    np.testing.assert_allclose(jacobian, np.array(numeric).T, atol=1e-4)


@pytest.mark.parametrize("shared_sd_px", [0.5, 2.0])
def test_a_shift_all_four_corners_share_counts_as_one_measurement(shared_sd_px: float) -> None:
    # Four independent corner factors of sigma s would give a common shift d of the corners
    # a chi-square of 4 d^2 / s^2; one sighting measures it once: d^2 / (s^2 + sd^2 / 4).
    values, motion, corners_px, local = _scene()
    sd_px, shift_px = 0.3, 1.5
    noise = sighting_noise(sd_px, shared_sd_px, huber_px=1e3)  # Huber far off
    factor = sighting_factor(1, 2, 3, motion, corners_px + shift_px, local, CALIBRATION, noise)
    chi2 = 2.0 * factor.error(values)
    # (in u and in v: twice)
    assert chi2 == pytest.approx(2 * shift_px**2 / (shared_sd_px**2 + sd_px**2 / 4.0), rel=1e-9)
    # The corners' own noise is independent: moving them apart is measured at sd_px.
    apart = corners_px + np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]]) * shift_px
    factor = sighting_factor(1, 2, 3, motion, apart, local, CALIBRATION, noise)
    assert 2.0 * factor.error(values) == pytest.approx(8 * shift_px**2 / sd_px**2, rel=1e-9)


def test_a_tag_behind_the_camera_gives_a_large_constant_error_not_an_exception() -> None:
    values, motion, corners_px, local = _scene()
    tag, body = values.atPose3(3), values.atPose3(1)
    # The tag mirrored through the body: 3 m to the right of a camera looking left.
    values.update(3, gtsam.Pose3(tag.rotation(), 2.0 * body.translation() - tag.translation()))
    noise = sighting_noise(0.3, 1.0, 20.0)
    factor = sighting_factor(1, 2, 3, motion, corners_px, local, CALIBRATION, noise)
    np.testing.assert_allclose(factor.unwhitenedError(values), 2.0 * CALIBRATION.fx())
    whitened, _ = factor.linearize(values).jacobian()
    assert not np.any(whitened)
