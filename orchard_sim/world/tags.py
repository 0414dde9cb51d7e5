"""AprilTag images (OpenCV) and the textured plate mesh they are shown on in MuJoCo."""

from __future__ import annotations

import cv2
import numpy as np

CELLS_WITH_BORDER = 10
"""A tag36h11 image is 8 x 8 cells of black border and code, plus one white cell around it."""

BLACK_CELLS = 8

TAG36H11_IDS = 587
"""Distinct ids of the tag36h11 family. The layout gives every bracket two tags, so at the
default 5 m spacing an orchard of 10 rows runs out past about 490 trees (150 m rows)."""


def tag_image(tag_id: int, pixels_per_cell: int = 12) -> np.ndarray:
    """The RGB image (H, W, 3) of tag36h11 ``tag_id`` with its white quiet zone."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    if not 0 <= tag_id < dictionary.bytesList.shape[0]:
        raise ValueError(f"tag36h11 has ids 0..{dictionary.bytesList.shape[0] - 1}, not {tag_id}")
    side = BLACK_CELLS * pixels_per_cell
    marker = cv2.aruco.generateImageMarker(dictionary, tag_id, side, borderBits=1)
    margin = pixels_per_cell * (CELLS_WITH_BORDER - BLACK_CELLS) // 2
    padded = cv2.copyMakeBorder(
        marker, margin, margin, margin, margin, cv2.BORDER_CONSTANT, value=255
    )
    return np.repeat(padded[:, :, None], 3, axis=2)


def plate_mesh(
    half_thickness_m: float, half_size_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A thin box whose +x face carries the whole texture; the other faces are white.

    Every face has its own four vertices, so each vertex has one texture coordinate (MJCF
    stores only per-vertex coordinates). Seen from the front (from +x), the image's top row is
    at +z and its left column at -y.

    Returns:
        vertices (24, 3), faces (12, 3), texture coordinates (24, 2).
    """
    t, h = half_thickness_m, half_size_m
    # Corners of each face, counter-clockwise seen from outside: (normal axis, sign).
    quads = {
        (0, 1): [(t, -h, -h), (t, h, -h), (t, h, h), (t, -h, h)],
        (0, -1): [(-t, h, -h), (-t, -h, -h), (-t, -h, h), (-t, h, h)],
        (1, 1): [(t, h, -h), (-t, h, -h), (-t, h, h), (t, h, h)],
        (1, -1): [(-t, -h, -h), (t, -h, -h), (t, -h, h), (-t, -h, h)],
        (2, 1): [(t, -h, h), (t, h, h), (-t, h, h), (-t, -h, h)],
        (2, -1): [(-t, -h, -h), (-t, h, -h), (t, h, -h), (t, -h, -h)],
    }
    vertices: list[tuple[float, float, float]] = []
    faces: list[list[int]] = []
    texcoord: list[tuple[float, float]] = []
    for key, corners in quads.items():
        base = len(vertices)
        vertices += corners
        faces += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
        if key == (0, 1):
            # MuJoCo samples texture row 0 at v = 0; the image's top row must be at +z.
            texcoord += [(0.0, 1.0), (1.0, 1.0), (1.0, 0.0), (0.0, 0.0)]
        else:
            texcoord += [(0.02, 0.02)] * 4  # the white quiet zone
    return np.array(vertices), np.array(faces), np.array(texcoord)
