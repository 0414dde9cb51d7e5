"""AprilTag images (OpenCV) and the textured plate mesh they are shown on in MuJoCo."""

from __future__ import annotations

import cv2
import numpy as np

CELLS_WITH_BORDER = 10
"""A tag36h11 image is 8 x 8 cells of black border and code, plus one white cell around it."""

BLACK_CELLS = 8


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
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A thin box whose +x face carries the whole texture; the other faces are white.

    Seen from the front (from +x), the image's top row is at +z and its left column at -y.

    Returns:
        vertices (8, 3), faces (12, 3), texture coordinates (5, 2), and per-face texture
        coordinate indices (12, 3).
    """
    t, h = half_thickness_m, half_size_m
    vertices = np.array([[x, y, z] for x in (-t, t) for y in (-h, h) for z in (-h, h)])
    # Vertex index = 4 * (x > 0) + 2 * (y > 0) + (z > 0).
    faces = np.array(
        [
            [4, 6, 7],
            [4, 7, 5],  # +x front: (-h,-h) (h,-h) (h,h) / (-h,-h) (h,h) (-h,h)
            [0, 1, 3],
            [0, 3, 2],  # -x back
            [0, 4, 5],
            [0, 5, 1],  # -y
            [2, 3, 7],
            [2, 7, 6],  # +y
            [0, 2, 6],
            [0, 6, 4],  # -z
            [1, 5, 7],
            [1, 7, 3],  # +z
        ]
    )
    # MuJoCo samples texture row 0 at v = 0; the image's top row must be at +z.
    texcoord = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0], [0.02, 0.02]])
    white = [4, 4, 4]
    face_texcoord = np.array([[0, 1, 2], [0, 2, 3]] + [white] * 10)
    return vertices, faces, texcoord, face_texcoord
