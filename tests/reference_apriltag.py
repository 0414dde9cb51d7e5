"""The reference AprilTag detector (the AprilTag 3 C library, through pupil-apriltags).

Tests use it to check that the world's tags are what a user's AprilTag library reads, and that
the project's OpenCV-based detector agrees with it on ids and corner order. The library is
driven by :func:`nav_stack.perception.apriltag.library_tags` (one detector per process, never
freed: see there why).
"""

from __future__ import annotations

import numpy as np

from nav_stack.perception.apriltag import library_tags


def reference_detections(gray: np.ndarray) -> dict[int, tuple[int, np.ndarray]]:
    """Tag id -> (corrected bits, corners (4, 2)) as the reference library reads a frame.

    Corners in the project's order (top-left, top-right, bottom-right, bottom-left as the tag
    is read upright) and OpenCV's pixel-centre convention.
    """
    return {read.tag_id: (read.hamming, read.corners_px) for read in library_tags(gray)}
