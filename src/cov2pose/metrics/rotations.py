"""Rotation and translation errors, and scalar-first (w, x, y, z) unit quaternions, in numpy.

All functions take arbitrary leading batch dimensions. The quaternion conversions are scipy's; the geodesic
angle is :func:`cov2pose.pose.geodesic_distance`, the one the training loss uses.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from cov2pose.pose import geodesic_distance


def _as_float(x, name: str, tail: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape[arr.ndim - len(tail) :] != tail:
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, tail))}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return arr


def rotation_error_deg(R_est, R_gt) -> np.ndarray | float:
    """Geodesic angle between rotations (..., 3, 3), in degrees (``cov2pose.pose.geodesic_distance``)."""
    R_est = _as_float(R_est, "R_est", (3, 3))
    R_gt = _as_float(R_gt, "R_gt", (3, 3))
    angle = np.degrees(geodesic_distance(torch.from_numpy(R_gt), torch.from_numpy(R_est)).numpy())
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
    q = normalize_quaternion(q)
    R = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True).as_matrix()
    return R.reshape(*q.shape[:-1], 3, 3)


def matrix_to_quaternion(R) -> np.ndarray:
    """Scalar-first unit quaternion (..., 4) with w >= 0 of rotation matrices (..., 3, 3)."""
    R = _as_float(R, "R", (3, 3))
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(scalar_first=True).reshape(*R.shape[:-2], 4)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_angle_deg(q_est, q_gt) -> np.ndarray | float:
    """Rotation angle 2 acos(|<q_est, q_gt>|) between scalar-first quaternions (..., 4), in degrees.

    Sign-invariant (q and -q are the same rotation); inputs are normalised first.
    """
    dot = np.abs(np.sum(normalize_quaternion(q_est) * normalize_quaternion(q_gt), axis=-1))
    angle = np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))
    return float(angle) if angle.ndim == 0 else angle
