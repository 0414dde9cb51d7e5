"""AprilTag detection and pose from a camera frame (tag36h11, OpenCV and the AprilTag library).

Tags are found and decoded by OpenCV with sub-pixel corners over the whole frame (6-8 ms for
1280x720 on one core of a quiet host), which decides what is detected. Each tag's corners
are then refined on a crop around it (a quad search over a whole noisy frame costs
0.3-0.6 s, over a crop milliseconds): by default by the AprilTag library (AprilTag 3 through
pupil-apriltags: edges fitted to the black border, 0.13 px RMS per axis from the true
corners), or, with ``corner_refinement="opencv"``, with OpenCV's AprilTag method (0.64 px,
whole pixels shifted into the square). Where the chosen method does not read the tag (leaves
over its white margin, small far tags) the next is used, down to OpenCV's sub-pixel corners
(~0.5 px inside the border: poses at 2 m come out ~4 cm long; under leaves a whole square
10 % small); each detection says which (``corner_method``) and its covariance uses that
method's noise. The pose is OpenCV's IPPE solution for a square whose edge is the black
square of the tag, not the printed plate with its margin.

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

import atexit
import threading
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
import pupil_apriltags

from nav_stack.messages import CameraFrame

_FAMILIES = {"tag36h11": cv2.aruco.DICT_APRILTAG_36h11}


SMALL_TAG_PX = 24.0
"""Shortest edge of a tag's black square, in pixels, below which its corners are stated
noisier (:meth:`AprilTagDetector.corner_sd_px`)."""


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
        corner_method: Where the corners come from: ``reference`` (the AprilTag library's edge
            fit), ``opencv_apriltag`` (OpenCV's AprilTag refinement) or ``opencv_subpix``.
        decision_margin: The AprilTag library's decision margin for a tag it read (the
            smallest difference between a code bit's intensity and the threshold; measured
            30-104 in the detection test), NaN where only OpenCV read it.
    """

    tag_id: int
    corners_px: np.ndarray
    position_m: np.ndarray
    rotation: np.ndarray
    reprojection_px: float = 0.0
    covariance: np.ndarray | None = None
    corner_method: str = "opencv_apriltag"
    decision_margin: float = float("nan")


class AprilTagDetector:
    """Detects tags of one family and size.

    Args:
        size_m: Edge of the black square.
        family: Tag family.
        pixel_sd_px: The corners' pixel noise the pose covariance is computed with, for the
            AprilTag library's corners (measured 0.13 px RMS per axis, 0.26 px p90, from
            the projected true corners; about twice that is stated).
        fallback_pixel_sd_px: The same for OpenCV's AprilTag refinement, where the library
            does not read the tag (measured 0.64 px RMS per axis, 1.2 px p90, mostly a shift
            into the black square; ``benchmarks/bench_tags.py``).
        subpix_pixel_sd_px: The same for OpenCV's sub-pixel corners, where neither reads the
            tag (0.55 px RMS on the benchmark's clear tags, but a tag neither refinement
            reads has leaves over its white border: one seen in the tag alley came out a
            whole square 10 % small, 1.6 px a corner, its range 0.3 m long at 3 m).
        corner_refinement: ``reference`` (the AprilTag library's corners where it reads the
            tag, else OpenCV's) or ``opencv`` (OpenCV's AprilTag refinement, else its
            sub-pixel corners). ``reference`` became the default once ``april_lio_sam``
            counted what a sighting's corners share once (its corner factors had counted the
            mount's calibration and the survey four times, and misled more with the better
            corners).
        min_decision_margin: The library's decision margin below which its read of a tag
            is not taken (its corners then come from OpenCV, with their larger noise): a
            code read that close to the threshold may be a wrong bit pattern. The AprilTag
            library's users commonly refuse under 20-50. Measured in the detection test's
            frames: 46-104 for the tags read without a corrected bit (1-8 m), 30-36 for far
            tags read with one or two bits corrected (7-8 m, seen beside the target).
        finder_threshold_dn: How much darker than its neighbourhood's mean a pixel must be
            for the whole-frame search to count it dark (OpenCV's ``adaptiveThreshConstant``,
            in 8-bit grey levels; OpenCV's default is 7). The camera's frames carry about
            4 levels of pixel noise (SD, estimated from the frames' Laplacian), and at 7,
            under 2 SD, the noise alone splits each threshold pass into ~25,000 contours that
            OpenCV traces and throws away: the search alone 14-18 ms a frame on one core,
            p95 18-21 ms (``benchmarks/bench_tags.py``'s 40 frames, field camera). At 10
            (2.5 SD) a pass has a few hundred and the search takes 6.5 ms, p95 7 ms; the
            whole detection of the 143 frames ``bench_graph.py``'s drive keeps, p50 / p95
            12.6-13.1 / 17.6-18.5 ms at 7 and 6.8-7.2 / 8.1-10.0 ms at 10. A tag's black
            square is tens of levels darker than its white border under any light the
            camera exposes for; what 10 loses are marginal reads. In bench_tags' frames two
            10-11 px tags (1.3 px a bit, which the library cannot read) came and went (two
            others appeared); over ``tag_stability``'s 270 frames 2 of 149 detections were
            lost (one tag 49 px wide at 2 m, two light levels, one frame each: the canopy
            touches its plate's top edge against a bright sky, and the black square no
            longer comes out of the threshold separate from the leaves); in the drive's
            frames 113 of 118 (10 lost, 5 gained; 9 of the lost at 2.7-4 m with leaves over
            their border, whose corners neither refinement read: OpenCV's sub-pixel ones,
            stated 3 px).
    """

    def __init__(
        self,
        size_m: float,
        family: str = "tag36h11",
        pixel_sd_px: float = 0.3,
        fallback_pixel_sd_px: float = 1.0,
        subpix_pixel_sd_px: float = 3.0,
        corner_refinement: str = "reference",
        min_decision_margin: float = 30.0,
        finder_threshold_dn: float = 10.0,
    ) -> None:
        if corner_refinement not in ("reference", "opencv"):
            raise ValueError(f"corner_refinement must be reference or opencv: {corner_refinement}")
        self.pixel_sd_px = pixel_sd_px
        self.fallback_pixel_sd_px = fallback_pixel_sd_px
        self.subpix_pixel_sd_px = subpix_pixel_sd_px
        self.min_decision_margin = min_decision_margin
        self.corner_refinement = corner_refinement
        self._family = family
        dictionary = cv2.aruco.getPredefinedDictionary(_FAMILIES[family])
        detectors = []
        for method in (cv2.aruco.CORNER_REFINE_SUBPIX, cv2.aruco.CORNER_REFINE_APRILTAG):
            parameters = cv2.aruco.DetectorParameters()
            parameters.cornerRefinementMethod = method
            if method == cv2.aruco.CORNER_REFINE_SUBPIX:  # the whole-frame search only
                parameters.adaptiveThreshConstant = finder_threshold_dn
            detectors.append(cv2.aruco.ArucoDetector(dictionary, parameters))
        self._finder, self._refiner = detectors
        h = 0.5 * size_m
        self._object = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def detect(self, frame: CameraFrame) -> list[TagDetection]:
        """All tags in a frame, with their poses."""
        gray = cv2.cvtColor(frame.image_rgb, cv2.COLOR_RGB2GRAY)
        found: dict[int, tuple[np.ndarray, str, float]] = {}
        corners, ids, _ = self._finder.detectMarkers(gray)
        for tag_corners, tag_id in zip(corners, [] if ids is None else ids.ravel(), strict=True):
            found[int(tag_id)] = self._refined(gray, int(tag_id), tag_corners.reshape(4, 2))
        camera_matrix = frame.intrinsics.matrix()
        coefficients = np.asarray(frame.intrinsics.distortion, dtype=float)
        distortion = coefficients if np.any(coefficients) else None
        out = []
        for found_id, (image_points, method, margin) in sorted(found.items()):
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
            information = j.T @ j / self._sd_px(method, image_points) ** 2
            covariance = np.linalg.pinv(information)
            out.append(
                TagDetection(
                    found_id,
                    image_points,
                    tvec.ravel(),
                    rotation,
                    float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))),
                    covariance,
                    method,
                    margin,
                )
            )
        return out

    def corner_sd_px(self, detection: TagDetection) -> float:
        """The pixel noise of a detection's corners: by how they were placed, and its size.

        A tag whose shortest edge spans under ``SMALL_TAG_PX`` pixels (3 px a bit) has a white
        border of under 3 px, which the lens' blur merges with what lies beyond it: its
        corners are pulled off by a fraction of a pixel that shrinks no further (measured,
        ``tag_stability``'s distances, the library's corners: 0.12 px RMS at 25-33 px a
        side, 0.2-0.3 px at 20 px, 0.34-0.43 px at 18 px with the bottom corners 0.5-0.9 px
        down and out; the poses' NEES 7-14 at 5.5 m with a flat 0.3 px). The noise stated
        grows as ``(SMALL_TAG_PX / edge)^2`` below it.
        """
        return self._sd_px(detection.corner_method, detection.corners_px)

    def _sd_px(self, corner_method: str, corners_px: np.ndarray) -> float:
        sd_px = {
            "reference": self.pixel_sd_px,
            "opencv_apriltag": self.fallback_pixel_sd_px,
        }.get(corner_method, self.subpix_pixel_sd_px)
        edge_px = float(np.min(np.linalg.norm(corners_px - np.roll(corners_px, 1, axis=0), axis=1)))
        return sd_px * max(1.0, SMALL_TAG_PX / max(edge_px, 1.0)) ** 2

    def _refined(
        self, gray: np.ndarray, tag_id: int, opencv_corners_px: np.ndarray
    ) -> tuple[np.ndarray, str, float]:
        """The best corners for a tag OpenCV found, their method, the library's margin.

        The margin is NaN if the library did not read the tag. On a crop around the tag (a quad
        search over a whole noisy 1280x720 frame costs 0.3-0.6 s, over a crop milliseconds): with
        ``corner_refinement="reference"`` the AprilTag library's corners where it reads the same id
        (edges fitted to the black border: 0.1-0.3 px from the true corners where OpenCV's AprilTag
        refinement is 0.5-1.2 px off), if its decision margin reaches ``min_decision_margin``; else
        OpenCV's AprilTag refinement, else OpenCV's sub-pixel corners. OpenCV decides what is
        detected; the library only places the corners of tags OpenCV found (alone it misses tags
        whose white margin the leaves cover). Corners in reference order (``_reference_order``).
        """
        span = float(np.ptp(opencv_corners_px, axis=0).max())
        lo = np.maximum(np.floor(opencv_corners_px.min(axis=0) - 0.75 * span - 4), 0).astype(int)
        hi = np.minimum(
            np.ceil(opencv_corners_px.max(axis=0) + 0.75 * span + 4),
            [gray.shape[1], gray.shape[0]],
        ).astype(int)
        crop = np.ascontiguousarray(gray[lo[1] : hi[1], lo[0] : hi[0]])
        margin = float("nan")
        if self.corner_refinement == "reference":
            for read in library_tags(crop, self._family):
                if read.tag_id == tag_id:
                    margin = read.decision_margin
                    if margin >= self.min_decision_margin:
                        return read.corners_px + lo, "reference", margin
        corners, ids, _ = self._refiner.detectMarkers(crop)
        for tag_corners, found_id in zip(corners, [] if ids is None else ids.ravel(), strict=True):
            if int(found_id) == tag_id:
                refined = tag_corners.reshape(4, 2).astype(float) + lo
                return _reference_order(refined), "opencv_apriltag", margin
        return _reference_order(opencv_corners_px.astype(float)), "opencv_subpix", margin


_LIBRARY_LOCK = threading.Lock()
_LIBRARY_DETECTORS: dict[str, pupil_apriltags.Detector] = {}


class LibraryTag(NamedTuple):
    """A tag the AprilTag library read (:func:`library_tags`)."""

    tag_id: int
    hamming: int  # bits corrected
    decision_margin: float
    corners_px: np.ndarray  # (4, 2) top-left first as read, OpenCV's pixel-centre convention


def library_tags(gray: np.ndarray, family: str = "tag36h11") -> list[LibraryTag]:
    """Every tag the AprilTag library reads in ``gray``.

    The library (AprilTag 3 through pupil-apriltags, full resolution, no blur) gives corners
    bottom-left first, counter-clockwise in the image, measured from pixel corners; they are
    returned top-left first as the tag is read, in OpenCV's pixel-centre convention (0.5 px
    less). Also the reference detector the tests hold the world's tags to.

    One library detector per family and process, used under a lock and never freed:
    pupil-apriltags 1.0.4's ``Detector.__del__`` destroys the family before the detector that
    still points at it, and freeing one corrupted the heap (the interpreter aborted later in
    unrelated code). At exit its pointer is dropped so that ``__del__`` does nothing.
    """
    with _LIBRARY_LOCK:
        detector = _LIBRARY_DETECTORS.get(family)
        if detector is None:
            detector = pupil_apriltags.Detector(
                families=family, quad_decimate=1.0, quad_sigma=0.0, refine_edges=True
            )
            _LIBRARY_DETECTORS[family] = detector
            atexit.register(setattr, detector, "tag_detector_ptr", None)
        found = detector.detect(np.ascontiguousarray(gray, dtype=np.uint8))
    return [
        LibraryTag(
            int(d.tag_id),
            int(d.hamming),
            float(d.decision_margin),
            np.asarray(d.corners, dtype=float)[[3, 2, 1, 0]] - 0.5,
        )
        for d in found
    ]


def _reference_order(opencv_corners_px: np.ndarray) -> np.ndarray:
    """OpenCV's corners of a reference-layout tag, reordered top-left, top-right, ... as read.

    OpenCV's tag36h11 dictionary holds every code turned 180 degrees from the reference
    AprilTag layout the world's tags are printed in (``orchard_sim.world.tags.tag_bits``), so
    it reads an upright reference tag upside down: its first corner is the tag's bottom-right.
    """
    return np.roll(opencv_corners_px, 2, axis=0)
