"""3D bounding boxes of posed objects drawn on images (OpenCV pinhole camera, BOP conventions).

Colours follow the paper's figures: prediction blue, ground truth green (RGB order, images are RGB).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from cov2pose.render.camera import project_points

BLUE = (0, 0, 255)
GREEN = (0, 255, 0)

# corner index = 4*ix + 2*iy + iz with i* in {0: min, 1: max}; an edge joins corners differing in one bit
BOX_EDGES: tuple[tuple[int, int], ...] = tuple(
    (a, a | bit) for a in range(8) for bit in (1, 2, 4) if not a & bit
)


def box_corners(lower: ArrayLike, upper: ArrayLike) -> np.ndarray:
    """The 8 corners (8, 3) of the axis-aligned box [lower, upper] in object coordinates."""
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,):
        raise ValueError(f"box_corners: expected 3 values each, got {lo.shape} and {hi.shape}")
    bits = np.array([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], dtype=bool)
    return np.where(bits, hi, lo)


def box_corners_from_points(points: np.ndarray) -> np.ndarray:
    """Corners (8, 3) of the axis-aligned bounding box of model points (P, 3)."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"points: expected shape (P, 3) with P >= 1, got {points.shape}")
    return box_corners(points.min(axis=0), points.max(axis=0))


def box_corners_from_models_info(info: Mapping[str, float]) -> np.ndarray:
    """Corners (8, 3) from a BOP models_info entry (min_x, min_y, min_z, size_x, size_y, size_z)."""
    lo = [float(info[f"min_{a}"]) for a in "xyz"]
    size = [float(info[f"size_{a}"]) for a in "xyz"]
    return box_corners(lo, np.add(lo, size))


def draw_box(
    image: np.ndarray, corners_px: np.ndarray, color: Sequence[int] = BLUE, thickness: int = 2
) -> np.ndarray:
    """Draw the 12 edges of a projected box (8, 2) on an RGB uint8 image in place; returns the image.

    Edges with a corner behind the camera are skipped rather than drawn wrongly.
    """
    import cv2

    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image: expected an RGB uint8 array (H, W, 3), got {image.dtype} {image.shape}")
    corners_px = np.asarray(corners_px, dtype=np.float64)
    if corners_px.shape != (8, 2):
        raise ValueError(f"corners_px: expected shape (8, 2), got {corners_px.shape}")
    # cv2 draws with sub-pixel precision given fixed-point coordinates (shift bits)
    shift = 4
    scale = 1 << shift
    for a, b in BOX_EDGES:
        pa, pb = corners_px[a], corners_px[b]
        if not (np.isfinite(pa).all() and np.isfinite(pb).all()):
            continue
        limit = 1e6  # keeps cv2's int32 fixed-point maths in range for far-off corners
        pa, pb = np.clip(pa, -limit, limit), np.clip(pb, -limit, limit)
        cv2.line(
            image,
            tuple(int(round(v * scale)) for v in pa),
            tuple(int(round(v * scale)) for v in pb),
            tuple(int(c) for c in color),
            thickness,
            cv2.LINE_AA,
            shift,
        )
    return image


def draw_pose_boxes(
    image: np.ndarray,
    K: np.ndarray,
    corners: np.ndarray,
    poses: Iterable[tuple[np.ndarray, np.ndarray, Sequence[int]]],
    thickness: int = 2,
) -> np.ndarray:
    """A copy of ``image`` with the box ``corners`` (8, 3) drawn at each (R, t, colour) in ``poses``."""
    out = np.ascontiguousarray(image, dtype=np.uint8).copy()
    for R, t, color in poses:
        draw_box(out, project_points(corners, K, R, t), color, thickness)
    return out


def save_pose_visualisation(
    path,
    image: np.ndarray,
    K: np.ndarray,
    corners: np.ndarray,
    R_pred: np.ndarray,
    t_pred: np.ndarray,
    R_gt: np.ndarray | None = None,
    t_gt: np.ndarray | None = None,
    label: str | None = None,
) -> None:
    """Write a PNG: ground truth in green (if given), prediction in blue, optional caption."""
    import cv2
    from PIL import Image

    poses = []
    if R_gt is not None and t_gt is not None:
        poses.append((R_gt, t_gt, GREEN))
    poses.append((R_pred, t_pred, BLUE))
    thickness = max(1, round(min(image.shape[:2]) / 240))
    out = draw_pose_boxes(image, K, corners, poses, thickness=thickness)
    if label:
        cv2.putText(out, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    from cov2pose._files import atomic_path

    with atomic_path(path) as tmp:
        Image.fromarray(out).save(tmp, format="PNG")
