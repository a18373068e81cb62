"""Pinhole camera helpers shared by the renderer and the dataset writer.

Convention (OpenCV / BOP): a model point X (mm) maps to the camera frame as ``x = R X + t`` and to the
image as ``(u, v, 1) ~ K x``, with ``u`` to the right, ``v`` down and the centre of pixel ``(col, row)``
at the integer coordinates ``(u, v) = (col, row)``.
"""

from __future__ import annotations

import numpy as np


def validate_intrinsics(K, width: int, height: int) -> np.ndarray:
    """Check an intrinsic matrix and an image size; return K as a float64 (3, 3) array.

    Raises ValueError naming what is wrong: a non-positive or non-integer image size, a K that is not
    3x3, not finite, with non-positive focal lengths, a last row other than (0, 0, 1), or a principal
    point outside the image.
    """
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"image {name} must be a positive integer, got {value!r}")
    if width > 16384 or height > 16384:
        raise ValueError(f"image size {width}x{height} is too large (at most 16384 per side)")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"intrinsics K must be a 3x3 matrix, got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise ValueError(f"intrinsics K must be finite, got {K.tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"intrinsics K needs positive focal lengths fx, fy, got {K[0, 0]}, {K[1, 1]}")
    if K[1, 0] != 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise ValueError(f"intrinsics K must be upper triangular with last row (0, 0, 1), got {K.tolist()}")
    if not (0 <= K[0, 2] <= width - 1 and 0 <= K[1, 2] <= height - 1):
        raise ValueError(
            f"principal point ({K[0, 2]}, {K[1, 2]}) of K lies outside the {width}x{height} image"
        )
    return K


def default_intrinsics(width: int, height: int) -> np.ndarray:
    """A LINEMOD-like camera (fx = fy = 572.4 px at 640x480) scaled to the image, centred principal point.

    The focal length scales with the image width, so the horizontal field of view stays about 58 degrees.
    """
    f = 572.4114 * width / 640.0
    K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    return validate_intrinsics(K, width, height)


def project_points(points, K, R, t) -> np.ndarray:
    """Project model points to pixel coordinates.

    points: (..., N, 3) model frame; K: (3, 3); R: (3, 3); t: (3,). Returns (..., N, 2) ``(u, v)`` in
    pixels with pixel centres at integers; NaN for points not in front of the camera (z <= 1e-9).
    """
    points = np.asarray(points, dtype=np.float64)
    x = points @ np.asarray(R, dtype=np.float64).T + np.asarray(t, dtype=np.float64).reshape(3)
    uvw = x @ np.asarray(K, dtype=np.float64).T
    z = uvw[..., 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(z > 1e-9, uvw[..., :2] / z, np.nan)


def opencv_to_gl_projection(K, width: int, height: int, near: float, far: float) -> np.ndarray:
    """4x4 matrix mapping OpenCV camera coordinates (x right, y down, z forward) to OpenGL clip space.

    The window is addressed so that framebuffer row ``r`` read back from OpenGL is image row ``v = r``
    (no flip needed) and image column ``c`` is ``u = c``. OpenGL samples pixel ``(c, r)`` at window
    coordinates ``(c + 0.5, r + 0.5)``; the image convention puts that pixel's centre at ``(u, v) = (c, r)``,
    hence the half-pixel shift: ``x_window = u + 0.5``, so ``x_ndc = 2 (u + 0.5) / width - 1``.
    Depth: ``z_ndc`` is -1 at ``z = near`` and +1 at ``z = far``.
    """
    K = np.asarray(K, dtype=np.float64)
    if not 0 < near < far:
        raise ValueError(f"clipping planes must satisfy 0 < near < far, got near={near}, far={far}")
    fx, s, cx = K[0]
    fy, cy = K[1, 1], K[1, 2]
    P = np.zeros((4, 4))
    P[0] = [2 * fx / width, 2 * s / width, 2 * (cx + 0.5) / width - 1.0, 0.0]
    P[1] = [0.0, 2 * fy / height, 2 * (cy + 0.5) / height - 1.0, 0.0]
    P[2] = [0.0, 0.0, (far + near) / (far - near), -2.0 * far * near / (far - near)]
    P[3] = [0.0, 0.0, 1.0, 0.0]
    return P
