"""A printed box: a cuboid of three different side lengths whose print, made here in code, breaks its shape
symmetry (a cereal or cracker box, as YCB-V is full of).

The shape alone is unchanged by the half turns about its three axes; each face carries its own background
colour, a band near its top edge, a large letter without 180-degree symmetry and an off-centre block, so no
half turn (nor any other rotation) leaves the appearance unchanged and the symmetry detector finds none.
The texture is one atlas (3 x 2 cells, one face per cell) mapped by per-face UVs; nothing is read from disk.
"""

from __future__ import annotations

import cv2
import numpy as np

from cov2pose.data.synthetic.objects import ObjectModel
from cov2pose.render import RenderMesh

# Side lengths along the model's x, y, z (mm): a box standing on its 60 x 40 base.
BOX_EXTENTS_MM = (60.0, 40.0, 90.0)
# Texels per millimetre of the print, and the border (texels) around each face that repeats its edge so
# that bilinear filtering never reads a neighbouring face.
_TEXELS_PER_MM = 4
_BORDER = 4
# One row per face: outward normal, the face's "right" axis (its "up" is normal x right, so the print reads
# unmirrored from outside), background and accent colours (RGB, 0..255), and its letter. Letters with no
# 180-degree symmetry (unlike N, S, Z, H, O, X) keep each face's half turn visible.
FACES = (
    ((1, 0, 0), (0, 1, 0), (200, 40, 40), (250, 220, 60), "F"),
    ((-1, 0, 0), (0, -1, 0), (40, 110, 200), (240, 240, 240), "R"),
    ((0, 1, 0), (-1, 0, 0), (240, 200, 40), (30, 30, 140), "G"),
    ((0, -1, 0), (1, 0, 0), (40, 160, 70), (250, 120, 30), "P"),
    ((0, 0, 1), (1, 0, 0), (245, 245, 235), (200, 30, 120), "L"),
    ((0, 0, -1), (1, 0, 0), (120, 60, 160), (120, 230, 220), "J"),
)


def printed_box_model(extents_mm: tuple[float, float, float] = BOX_EXTENTS_MM) -> ObjectModel:
    """The printed box centred at the origin: 24 vertices (4 per face, flat normals, per-face UVs), 12
    outward-wound triangles, and its print as a texture atlas. No symmetry is declared: the detector
    judges the print (see :mod:`cov2pose.data.synthetic.symmetry`)."""
    half = np.asarray(extents_mm, dtype=np.float64) / 2.0
    vertices: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    uv: list[tuple[float, float]] = []
    faces: list[tuple[int, int, int]] = []
    tiles: list[tuple[int, int, np.ndarray]] = []
    cell = int(np.ceil(max(extents_mm) * _TEXELS_PER_MM)) + 2 * _BORDER
    atlas_w, atlas_h = 3 * cell, 2 * cell
    for index, (normal, right, background, accent, letter) in enumerate(FACES):
        n, u = np.asarray(normal, dtype=np.float64), np.asarray(right, dtype=np.float64)
        v = np.cross(n, u)
        width_mm, height_mm = float(2 * np.abs(u) @ half), float(2 * np.abs(v) @ half)
        col, row = index % 3, index // 3
        x0, y0 = col * cell + _BORDER, row * cell + _BORDER  # the face's top-left texel in the atlas
        w_px, h_px = round(width_mm * _TEXELS_PER_MM), round(height_mm * _TEXELS_PER_MM)
        tiles.append((x0, y0, face_print(h_px, w_px, background, accent, letter)))
        first = len(vertices)
        for s, t in ((0, 0), (1, 0), (1, 1), (0, 1)):  # counter-clockwise seen from outside
            vertices.append(n * half + (2 * s - 1) * u * (width_mm / 2) + (2 * t - 1) * v * (height_mm / 2))
            normals.append(n)
            uv.append(((x0 + s * w_px) / atlas_w, 1.0 - (y0 + (1 - t) * h_px) / atlas_h))
        faces += [(first, first + 1, first + 2), (first, first + 2, first + 3)]
    texture = _atlas(atlas_h, atlas_w, tiles)
    mesh = RenderMesh(
        np.asarray(vertices), np.asarray(faces, dtype=np.int64), np.asarray(normals), np.asarray(uv), texture
    )
    return ObjectModel(name="printed_box", mesh=mesh, source="cov2pose.data.synthetic.printed_box")


def face_print(
    height: int, width: int, background: tuple[int, int, int], accent: tuple[int, int, int], letter: str
) -> np.ndarray:
    """(height, width, 3) uint8 RGB print of one face, row 0 at its top: a band below the top edge, a
    large letter left of centre and a block in the lower right corner, none of them centred."""
    image = np.empty((height, width, 3), np.uint8)
    image[:] = background
    image[int(0.10 * height) : int(0.22 * height)] = accent
    dark = tuple(int(c * 0.25) for c in background)
    font = cv2.FONT_HERSHEY_DUPLEX
    (text_w, text_h), _ = cv2.getTextSize(letter, font, 1.0, 1)
    scale = min(0.55 * width / text_w, 0.40 * height / text_h)
    origin = (int(0.08 * width), int(0.72 * height))
    cv2.putText(image, letter, origin, font, scale, dark, max(2, round(2.5 * scale)), cv2.LINE_AA)
    side, margin = int(0.22 * min(width, height)), int(0.08 * height)
    image[height - margin - side : height - margin, width - 2 * side : width - side] = accent
    return image


def _atlas(height: int, width: int, tiles: list[tuple[int, int, np.ndarray]]) -> np.ndarray:
    """The texture: each face's print at its place, with a border that repeats the print's edge."""
    atlas = np.zeros((height, width, 3), np.uint8)
    for x0, y0, image in tiles:
        padded = np.pad(image, ((_BORDER, _BORDER), (_BORDER, _BORDER), (0, 0)), mode="edge")
        h, w = padded.shape[:2]
        atlas[y0 - _BORDER : y0 - _BORDER + h, x0 - _BORDER : x0 - _BORDER + w] = padded
    return atlas
