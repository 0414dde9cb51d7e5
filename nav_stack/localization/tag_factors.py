"""One factor per AprilTag sighting: the four corners together, with the errors they share.

A tag's four corners are measured in one image through one camera mount and lie on one
surveyed plate, so most of their error is the same for all four: the mount's calibration
(0.3 deg is 3.3 px at a 623 px focal length), the tag's survey (1 cm is 2 px at 3 m), the
lens' focal lengths, the frame's time stamp. Four independent 2-D projection factors whose
pixel sigma stands in for those errors count them four times per sighting, and once more for
every sighting of the run (the mount is the same in all of them). Here:

- the camera mount is a variable (one ``Pose3`` per camera, its prior the robot's calibration
  with the calibration's stated accuracy), so every sighting shares it and the graph can
  refine it as a calibration would;
- each surveyed tag is a ``Pose3`` landmark (its prior the survey, with its stated accuracy:
  the plate moves as a whole, its corners do not move apart);
- a sighting is one 8-D factor on (keyframe pose, mount, tag) whose noise is the detector's
  own per-corner noise plus what the variables do not model and all four corners share
  (focal lengths, stamps, the body's motion from the keyframe to the frame): covariance
  ``sd_px^2 I_8 + shared_sd_px^2 (1 1^T kron I_2)``.

The camera at the frame is ``keyframe (x) motion (x) mount`` with ``motion`` the body's
measured motion from the keyframe to the frame. Jacobians are analytic (gtsam's own:
``Pose3.compose``, ``Pose3.transformFrom``, ``PinholeCameraCal3_S2.project``).
"""

from __future__ import annotations

import gtsam
import numpy as np


def sighting_noise(sd_px: float, shared_sd_px: float, huber_px: float) -> gtsam.noiseModel.Base:
    """The 8-D noise of a sighting's corners (Huber kernel).

    Args:
        sd_px: Each corner's own pixel noise (the detector's).
        shared_sd_px: Pixel error all four corners share and no variable models.
        huber_px: A shift of all four corners by this much is where the factor starts to
            count linearly (a wrong detection or a swapped id weighs little).
    """
    covariance = sd_px**2 * np.eye(8) + shared_sd_px**2 * np.kron(np.ones((4, 4)), np.eye(2))
    # A common shift d of the four corners has a whitened norm 2 d / sqrt(sd^2 + 4 shared^2).
    k = 2.0 * huber_px / np.sqrt(sd_px**2 + 4.0 * shared_sd_px**2)
    return gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(k),
        gtsam.noiseModel.Gaussian.Covariance(covariance),
    )


def sighting_factor(
    body_key: int,
    mount_key: int,
    tag_key: int,
    motion: gtsam.Pose3,
    corners_px: np.ndarray,
    corners_in_tag_m: np.ndarray,
    calibration: gtsam.Cal3_S2,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:
    """A factor on (keyframe pose, camera mount, tag pose) for one sighting's four corners.

    Args:
        body_key: The keyframe's body pose (in the map).
        mount_key: The camera's optical frame on the body.
        tag_key: The tag's frame in the map.
        motion: The body at the frame in the keyframe's body frame.
        corners_px: (4, 2) measured corners, undistorted.
        corners_in_tag_m: (4, 3) the same corners in the tag's frame.
        calibration: The believed pinhole intrinsics.
        noise: :func:`sighting_noise`.
    """
    measured = np.asarray(corners_px, dtype=float).reshape(8)
    local = [np.asarray(c, dtype=float) for c in corners_in_tag_m]
    behind = np.full(8, 2.0 * calibration.fx())  # gtsam's projection factors' value

    def error(
        this: gtsam.CustomFactor, values: gtsam.Values, jacobians: list[np.ndarray] | None
    ) -> np.ndarray:
        keys = this.keys()
        body, mount, tag = (values.atPose3(keys[i]) for i in range(3))
        d_frame = np.zeros((6, 6), order="F")
        d_camera_frame = np.zeros((6, 6), order="F")
        d_camera_mount = np.zeros((6, 6), order="F")
        frame = body.compose(motion, d_frame, None)
        camera = gtsam.PinholeCameraCal3_S2(
            frame.compose(mount, d_camera_frame, d_camera_mount), calibration
        )
        projected = np.empty(8)
        d_pose = np.zeros((8, 6))
        d_tag = np.zeros((8, 6))
        dp_pose = np.zeros((2, 6), order="F")
        dp_point = np.zeros((2, 3), order="F")
        dw_tag = np.zeros((3, 6), order="F")
        for k, corner in enumerate(local):
            world = tag.transformFrom(corner, dw_tag, None)
            try:
                projected[2 * k : 2 * k + 2] = camera.project(world, dp_pose, dp_point, None)
            except RuntimeError:  # behind the camera (cheirality)
                if jacobians is not None:
                    for i in range(3):
                        jacobians[i] = np.zeros((8, 6))
                return behind
            d_pose[2 * k : 2 * k + 2] = dp_pose
            d_tag[2 * k : 2 * k + 2] = dp_point @ dw_tag
        if jacobians is not None:
            jacobians[0] = d_pose @ d_camera_frame @ d_frame
            jacobians[1] = d_pose @ d_camera_mount
            jacobians[2] = d_tag
        return projected - measured

    return gtsam.CustomFactor(noise, [body_key, mount_key, tag_key], error)
