"""AprilTag detection and pose from a camera frame (OpenCV's ArUco module, tag36h11).

Tags are found with sub-pixel corners over the whole frame (6-20 ms for 1280x720; about 1 cm
at 2 m), then each tag's corners are refined with the AprilTag method on a crop around it
(without refinement they sit ~0.5 px inside the black border and poses at 2 m come out ~4 cm
long; over a whole noisy frame that method costs 0.3-0.6 s, over a crop milliseconds). Where
it gives up (tags in deep shadow, small far tags) the sub-pixel corners are kept. The pose
is OpenCV's IPPE solution for a square whose edge is the black square of the tag, not the
printed plate with its margin.

Tags are printed in the reference AprilTag layout (the AprilTag library's ``tag36_11_*.png``;
OpenCV's dictionary holds the same codes turned 180 degrees, undone in ``_reference_order``).
Frame convention (one for every consumer): a tag's frame has its origin at the centre of the
black square, x to the right and y up as the tag is read upright from the front, z out of its
face towards whoever reads it; detections give it in the camera's optical frame (x right, y
down, z forward). The reference library's tag frame (x right, y down, z into the tag) is this
one turned 180 degrees about x; both agree on which way is up on the printed tag.

Each detection carries the RMS reprojection error of its four corners and the
pose's covariance from the corners' pixel noise, ``sigma_px^2 (J^T J)^-1`` with ``J`` the
Jacobian of the projected corners by (rotation vector, translation): it grows with the range
and with the viewing angle. Close to square-on, a small tag's tilt is nearly unobservable
(the two IPPE solutions nearly tie), and the covariance says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nav_stack.messages import CameraFrame

_FAMILIES = {"tag36h11": cv2.aruco.DICT_APRILTAG_36h11}


@dataclass(frozen=True)
class TagDetection:
    """One detected tag.

    Attributes:
        tag_id: Decoded id.
        corners_px: (4, 2) image corners: top-left, top-right, bottom-right, bottom-left.
        position_m: (3,) tag centre in the camera's optical frame (x right, y down, z fwd).
        rotation: (3, 3) tag frame (x right, y up, z out of the tag) in the optical frame.
        reprojection_px: RMS distance of the corners from where the pose projects them.
        covariance: (6, 6) of (rotation vector, position) from the corners' pixel noise.
    """

    tag_id: int
    corners_px: np.ndarray
    position_m: np.ndarray
    rotation: np.ndarray
    reprojection_px: float = 0.0
    covariance: np.ndarray | None = None


class AprilTagDetector:
    """Detects tags of one family and size.

    Args:
        size_m: Edge of the black square.
        family: Tag family.
        pixel_sd_px: The corners' pixel noise the pose covariance is computed with.
    """

    def __init__(self, size_m: float, family: str = "tag36h11", pixel_sd_px: float = 0.3) -> None:
        self.pixel_sd_px = pixel_sd_px
        dictionary = cv2.aruco.getPredefinedDictionary(_FAMILIES[family])
        detectors = []
        for method in (cv2.aruco.CORNER_REFINE_SUBPIX, cv2.aruco.CORNER_REFINE_APRILTAG):
            parameters = cv2.aruco.DetectorParameters()
            parameters.cornerRefinementMethod = method
            detectors.append(cv2.aruco.ArucoDetector(dictionary, parameters))
        self._finder, self._refiner = detectors
        h = 0.5 * size_m
        self._object = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def detect(self, frame: CameraFrame) -> list[TagDetection]:
        """All tags in a frame, with their poses."""
        gray = cv2.cvtColor(frame.image_rgb, cv2.COLOR_RGB2GRAY)
        found: dict[int, np.ndarray] = {}
        corners, ids, _ = self._finder.detectMarkers(gray)
        for tag_corners, tag_id in zip(corners, [] if ids is None else ids.ravel(), strict=True):
            found[int(tag_id)] = _reference_order(
                self._refined(gray, int(tag_id), tag_corners.reshape(4, 2))
            )
        camera_matrix = frame.intrinsics.matrix()
        coefficients = np.asarray(frame.intrinsics.distortion, dtype=float)
        distortion = coefficients if np.any(coefficients) else None
        out = []
        for found_id, image_points in sorted(found.items()):
            ok, rvec, tvec = cv2.solvePnP(
                self._object,
                image_points,
                camera_matrix,
                distortion,
                flags=cv2.SOLVEPNP_IPPE_SQUARE,
            )
            if not ok:
                continue
            rotation, _ = cv2.Rodrigues(rvec)
            projected, jacobian = cv2.projectPoints(
                self._object, rvec, tvec, camera_matrix, distortion
            )
            residual = projected.reshape(4, 2) - image_points
            j = jacobian[:, :6]
            information = j.T @ j / self.pixel_sd_px**2
            covariance = np.linalg.pinv(information)
            out.append(
                TagDetection(
                    found_id,
                    image_points,
                    tvec.ravel(),
                    rotation,
                    float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))),
                    covariance,
                )
            )
        return out

    def _refined(self, gray: np.ndarray, tag_id: int, corners_px: np.ndarray) -> np.ndarray:
        """The AprilTag method's corners for a tag found with sub-pixel ones, where it works.

        The AprilTag refinement runs on a crop around the tag (its quad search over a whole
        noisy 1280x720 frame costs 0.3-0.6 s; over a crop, milliseconds).
        """
        span = float(np.ptp(corners_px, axis=0).max())
        lo = np.maximum(np.floor(corners_px.min(axis=0) - 0.75 * span - 4), 0).astype(int)
        hi = np.minimum(
            np.ceil(corners_px.max(axis=0) + 0.75 * span + 4), [gray.shape[1], gray.shape[0]]
        ).astype(int)
        crop = np.ascontiguousarray(gray[lo[1] : hi[1], lo[0] : hi[0]])
        corners, ids, _ = self._refiner.detectMarkers(crop)
        for tag_corners, found_id in zip(corners, [] if ids is None else ids.ravel(), strict=True):
            if int(found_id) == tag_id:
                return tag_corners.reshape(4, 2).astype(float) + lo
        return corners_px.astype(float)


def _reference_order(opencv_corners_px: np.ndarray) -> np.ndarray:
    """OpenCV's corners of a reference-layout tag, reordered top-left, top-right, ... as read.

    OpenCV's tag36h11 dictionary holds every code turned 180 degrees from the reference
    AprilTag layout the world's tags are printed in (``orchard_sim.world.tags.tag_bits``), so
    it reads an upright reference tag upside down: its first corner is the tag's bottom-right.
    """
    return np.roll(opencv_corners_px, 2, axis=0)
