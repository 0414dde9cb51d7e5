"""The reference AprilTag detector (the AprilTag 3 C library, through pupil-apriltags).

Tests use it to check that the world's tags are what a user's AprilTag library reads, and that
the project's OpenCV-based detector agrees with it on ids and corner order.

One detector per process, never freed: pupil-apriltags 1.0.4's ``Detector.__del__`` destroys
the tag family before the detector that still points at it, and a freed detector corrupted the
heap and aborted the interpreter later in unrelated code. At exit the pointer is dropped so its
``__del__`` does nothing (the process's memory goes with it).
"""

from __future__ import annotations

import atexit
import functools

import numpy as np
import pupil_apriltags


@functools.cache
def reference_detector() -> pupil_apriltags.Detector:
    """The process's one reference tag36h11 detector (full resolution, no blur)."""
    detector = pupil_apriltags.Detector(
        families="tag36h11", quad_decimate=1.0, quad_sigma=0.0, refine_edges=True
    )

    def forget() -> None:
        detector.tag_detector_ptr = None

    atexit.register(forget)
    return detector


def reference_detections(gray: np.ndarray) -> dict[int, tuple[int, np.ndarray]]:
    """Tag id -> (corrected bits, corners (4, 2)) as the reference library reads a frame.

    Corners in the project's order (top-left, top-right, bottom-right, bottom-left as the tag
    is read upright) and OpenCV's pixel-centre convention: the library gives them bottom-left
    first, counter-clockwise in the image, and measures from pixel corners (0.5 px off).
    """
    out = {}
    for found in reference_detector().detect(np.ascontiguousarray(gray, dtype=np.uint8)):
        corners = np.asarray(found.corners, dtype=float)[[3, 2, 1, 0]] - 0.5
        out[int(found.tag_id)] = (int(found.hamming), corners)
    return out
