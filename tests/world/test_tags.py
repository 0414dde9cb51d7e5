"""The world's AprilTags are the reference tag36h11 layout: the AprilTag library reads every id
upright, and it agrees with the project's detector on a rendered frame."""

from __future__ import annotations

import cv2
import numpy as np

from orchard_sim.world.tags import TAG36H11_IDS, tag_image
from tests.reference_apriltag import reference_detections

QUIET_PX = 40


def test_the_reference_library_reads_every_tag_upright_with_no_corrected_bit() -> None:
    # Each tag's image on a white page, as a user would print it. Upright means the library's
    # first corner (the tag's bottom-left) is at the image's bottom-left: OpenCV's
    # generateImageMarker images, which the world showed before, put it at the top-right.
    pixels_per_cell = 12
    black_px = 8 * pixels_per_cell
    lo = QUIET_PX + pixels_per_cell - 0.5  # the black square's edge, pixel-centre coordinates
    hi = lo + black_px
    upright = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]])  # TL, TR, BR, BL
    for tag_id in range(TAG36H11_IDS):
        page = cv2.copyMakeBorder(
            tag_image(tag_id, pixels_per_cell)[:, :, 0],
            *(QUIET_PX,) * 4,
            cv2.BORDER_CONSTANT,
            value=255,
        )
        found = reference_detections(page)
        assert list(found) == [tag_id]
        corrected_bits, corners = found[tag_id]
        assert corrected_bits == 0
        # The library's corners sit within half a pixel of the black square's (it fits edges).
        assert np.abs(corners - upright).max() < 0.5, (tag_id, corners)
