"""What a ground-truth pose and a camera must be, checked where a reader loads them.

Each function returns None for a valid value, else a short description of what is wrong; the reader that
calls it adds the file and the entry (scene, image, instance) to the message. No torch, no I/O.
"""

from __future__ import annotations

import numpy as np

# max |R^T R - I| accepted for an annotated rotation: BOP files store 8 to 17 significant digits, so a real
# rotation is orthonormal to ~1e-7; anything beyond 1e-3 is not a rotation.
ROTATION_TOLERANCE = 1e-3


def rotation_problem(R: np.ndarray, tolerance: float = ROTATION_TOLERANCE) -> str | None:
    """None if ``R`` is a finite (3, 3) rotation (orthonormal within ``tolerance``, det +1)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        return f"shape {R.shape}, expected (3, 3)"
    if not np.isfinite(R).all():
        return "non-finite entries"
    error = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if error > tolerance or det <= 0:
        return (
            f"not a rotation (max|R^T R - I| = {error:.3g}, det = {det:.3g}); expected an orthonormal 3x3 "
            f"matrix with det +1 (tolerance {tolerance:g})"
        )
    return None


def translation_problem(t: np.ndarray) -> str | None:
    """None if ``t`` is a finite (3,) translation that puts the object in front of the camera (t_z > 0)."""
    t = np.asarray(t, dtype=np.float64)
    if t.shape != (3,):
        return f"shape {t.shape}, expected (3,)"
    if not np.isfinite(t).all():
        return "non-finite entries"
    if t[2] <= 0:
        return f"t_z = {t[2]:g}; expected the object in front of the camera (t_z > 0)"
    return None


def intrinsics_problem(K: np.ndarray) -> str | None:
    """None if ``K`` is a finite pinhole matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        return f"shape {K.shape}, expected (3, 3)"
    if not np.isfinite(K).all():
        return "non-finite entries"
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        return f"focal lengths fx = {K[0, 0]:g}, fy = {K[1, 1]:g}; expected both > 0"
    if np.abs(K[[1, 2, 2], [0, 0, 1]]).max() > 1e-9 or abs(K[2, 2] - 1.0) > 1e-6:
        return f"last rows {K[1:].tolist()}; expected [[0, fy, cy], [0, 0, 1]]"
    return None
