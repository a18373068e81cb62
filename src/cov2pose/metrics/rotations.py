"""Rotation and translation errors, and scalar-first (w, x, y, z) unit quaternions, in numpy.

All functions take arbitrary leading batch dimensions.
"""

from __future__ import annotations

import numpy as np


def _as_float(x, name: str, tail: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape[arr.ndim - len(tail) :] != tail:
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, tail))}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return arr


def rotation_error_deg(R_est, R_gt) -> np.ndarray | float:
    """Geodesic angle between rotations (..., 3, 3), in degrees.

    Uses atan2(|sin|, cos) from the skew and trace parts, accurate near 0 and 180 degrees where acos is not.
    """
    R_est = _as_float(R_est, "R_est", (3, 3))
    R_gt = _as_float(R_gt, "R_gt", (3, 3))
    D = np.einsum("...ji,...jk->...ik", R_gt, R_est)  # R_gt^T R_est
    cos = (np.trace(D, axis1=-2, axis2=-1) - 1.0) / 2.0
    skew = np.stack(
        [D[..., 2, 1] - D[..., 1, 2], D[..., 0, 2] - D[..., 2, 0], D[..., 1, 0] - D[..., 0, 1]], -1
    )
    sin = np.linalg.norm(skew, axis=-1) / 2.0
    angle = np.degrees(np.arctan2(sin, cos))
    return float(angle) if angle.ndim == 0 else angle


def translation_error(t_est, t_gt) -> np.ndarray | float:
    """Euclidean distance between translations (..., 3) (or (..., 3, 1)), in their unit (mm for BOP)."""
    t_est = np.asarray(t_est, dtype=np.float64)
    t_gt = np.asarray(t_gt, dtype=np.float64)
    if t_est.shape[-2:] == (3, 1):
        t_est = t_est[..., 0]
    if t_gt.shape[-2:] == (3, 1):
        t_gt = t_gt[..., 0]
    t_est, t_gt = _as_float(t_est, "t_est", (3,)), _as_float(t_gt, "t_gt", (3,))
    d = np.linalg.norm(t_est - t_gt, axis=-1)
    return float(d) if d.ndim == 0 else d


def normalize_quaternion(q) -> np.ndarray:
    """Unit quaternion (..., 4); a zero quaternion raises ValueError."""
    q = _as_float(q, "q", (4,))
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("q: contains a zero quaternion, which is no rotation")
    return q / n


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of scalar-first quaternions (..., 4) (Hamilton convention, active)."""
    w, x, y, z = np.moveaxis(normalize_quaternion(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quaternion(R) -> np.ndarray:
    """Scalar-first unit quaternion (..., 4) with w >= 0 of rotation matrices (..., 3, 3)."""
    R = _as_float(R, "R", (3, 3))
    # Shepperd's method: divide by the largest of the four candidate squared components
    m = R
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cand = np.stack(
        [
            1 + tr,
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ],
        -1,
    )
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], -1)[..., 0], 1e-300)) * 2  # = 4 * |q_k|
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    s01, s02, s12 = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    options = np.stack(
        [
            np.stack([s / 4, d21 / s, d02 / s, d10 / s], -1),
            np.stack([d21 / s, s / 4, s01 / s, s02 / s], -1),
            np.stack([d02 / s, s01 / s, s / 4, s12 / s], -1),
            np.stack([d10 / s, s02 / s, s12 / s, s / 4], -1),
        ],
        -2,
    )
    q = np.take_along_axis(options, k[..., None, None], -2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_angle_deg(q_est, q_gt) -> np.ndarray | float:
    """Rotation angle 2 acos(|<q_est, q_gt>|) between scalar-first quaternions (..., 4), in degrees.

    Sign-invariant (q and -q are the same rotation); inputs are normalised first.
    """
    dot = np.abs(np.sum(normalize_quaternion(q_est) * normalize_quaternion(q_gt), axis=-1))
    angle = np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))
    return float(angle) if angle.ndim == 0 else angle
