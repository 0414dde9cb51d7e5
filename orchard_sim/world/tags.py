"""AprilTag images (tag36h11, reference layout) and the textured plate they are shown on."""

from __future__ import annotations

import cv2
import numpy as np

CELLS_WITH_BORDER = 10
"""A tag36h11 image is 8 x 8 cells of black border and code, plus one white cell around it."""

BLACK_CELLS = 8

TAG36H11_IDS = 587
"""Distinct ids of the tag36h11 family. The layout gives every bracket two tags, so at the
default 5 m spacing an orchard of 10 rows runs out past about 490 trees (150 m rows)."""


def tag_bits(tag_id: int) -> np.ndarray:
    """The 6 x 6 data bits of tag36h11 ``tag_id`` in the reference layout (1 = white).

    The reference layout is the AprilTag library's (its ``tag36_11_*.png`` images, read by its
    detector with no rotation). OpenCV's dictionary stores the same codes turned 180 degrees:
    its ``generateImageMarker`` draws every tag36h11 code upside down relative to the reference
    (checked for every id with the reference C detector in ``tests/world/test_tags.py``), so
    the bits are turned back here.
    """
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    if not 0 <= tag_id < dictionary.bytesList.shape[0]:
        raise ValueError(f"tag36h11 has ids 0..{dictionary.bytesList.shape[0] - 1}, not {tag_id}")
    opencv_bits = cv2.aruco.Dictionary.getBitsFromByteList(
        dictionary.bytesList[tag_id : tag_id + 1], dictionary.markerSize
    )
    return np.rot90(opencv_bits, 2).astype(np.uint8)


def tag_image(tag_id: int, pixels_per_cell: int = 12) -> np.ndarray:
    """The RGB image (H, W, 3) of tag36h11 ``tag_id`` in the reference layout, upright.

    10 x 10 cells: a white quiet zone one cell wide, the black border one cell wide, and the
    6 x 6 data bits (:func:`tag_bits`). The image's top row is the tag's top as the reference
    AprilTag detector reads it (its first corner, the tag's bottom-left, at the image's
    bottom-left).
    """
    cells = np.full((CELLS_WITH_BORDER, CELLS_WITH_BORDER), 255, dtype=np.uint8)
    margin = (CELLS_WITH_BORDER - BLACK_CELLS) // 2
    cells[margin:-margin, margin:-margin] = 0
    data = margin + 1
    cells[data:-data, data:-data] = 255 * tag_bits(tag_id)
    pixels = np.kron(cells, np.ones((pixels_per_cell, pixels_per_cell), dtype=np.uint8))
    return np.repeat(pixels[:, :, None], 3, axis=2)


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


def black_square_corners_m(
    face_centre_m: np.ndarray, normal_xy: np.ndarray, size_m: float
) -> np.ndarray:
    """(4, 3) world corners of a vertical tag's black square: the truth a detector is held to.

    Top-left, top-right, bottom-right, bottom-left as the tag is read upright from the front
    (the order of ``nav_stack.perception.apriltag.TagDetection.corners_px``).

    Args:
        face_centre_m: The centre of the printed face (the plate's front, not its middle).
        normal_xy: The horizontal direction the face looks in.
        size_m: Edge of the black square.
    """
    out = np.array([normal_xy[0], normal_xy[1], 0.0]) / np.hypot(normal_xy[0], normal_xy[1])
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(up, out)
    h = 0.5 * size_m
    signs = np.array([[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])
    return np.asarray(face_centre_m, float) + h * (signs[:, :1] * right + signs[:, 1:] * up)
