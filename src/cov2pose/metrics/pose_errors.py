"""ADD, ADI (ADD-S) and ADD(-S) correctness (Hinterstoisser et al. ACCV'12; bop_toolkit ``pose_error.py``).

Poses are object-to-camera (``x_cam = R x_obj + t``); points and translations share one unit (BOP: mm).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _pose(R, t, name: str) -> tuple[np.ndarray, np.ndarray]:
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"R_{name}: expected shape (3, 3), got {R.shape}")
    if t.shape not in ((3,), (3, 1)):
        raise ValueError(f"t_{name}: expected shape (3,) or (3, 1), got {t.shape}")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise ValueError(f"R_{name}, t_{name}: contain NaN or infinite values")
    return R, t.reshape(3)


def _points(pts) -> np.ndarray:
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"pts: expected a non-empty (P, 3) array of model points, got shape {pts.shape}")
    return pts


def _poses(R, t, name: str) -> tuple[np.ndarray, np.ndarray]:
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if t.ndim == 3 and t.shape[-2:] == (3, 1):
        t = t[..., 0]
    if R.ndim != 3 or R.shape[1:] != (3, 3) or t.shape != (len(R), 3):
        raise ValueError(
            f"R_{name}, t_{name}: expected shapes (N, 3, 3) and (N, 3), got {R.shape} and {t.shape}"
        )
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise ValueError(f"R_{name}, t_{name}: contain NaN or infinite values")
    return R, t


def add(R_est, t_est, R_gt, t_gt, pts) -> float:
    """ADD: mean distance between the model points moved by the estimated and by the true pose."""
    R_est, t_est = _pose(R_est, t_est, "est")
    R_gt, t_gt = _pose(R_gt, t_gt, "gt")
    pts = _points(pts)
    # (R_est - R_gt) p + (t_est - t_gt): one product instead of two transforms
    diff = pts @ (R_est - R_gt).T + (t_est - t_gt)
    return float(np.linalg.norm(diff, axis=1).mean())


def adi(R_est, t_est, R_gt, t_gt, pts) -> float:
    """ADI / ADD-S: mean distance from each true-pose point to the nearest estimated-pose point (KD-tree)."""
    R_est, t_est = _pose(R_est, t_est, "est")
    R_gt, t_gt = _pose(R_gt, t_gt, "gt")
    pts = _points(pts)
    tree = cKDTree(pts @ R_est.T + t_est)
    dist, _ = tree.query(pts @ R_gt.T + t_gt, k=1)
    return float(np.mean(dist))


def _pose_pairs(R_est, t_est, R_gt, t_gt):
    """Checked (N, 3, 3) / (N, 3) estimated and true poses, the same N for both."""
    R_est, t_est = _poses(R_est, t_est, "est")
    R_gt, t_gt = _poses(R_gt, t_gt, "gt")
    if len(R_est) != len(R_gt):
        raise ValueError(
            f"R_est and R_gt: expected the same number of poses, got {len(R_est)} and {len(R_gt)}"
        )
    return R_est, t_est, R_gt, t_gt


def add_batch(R_est, t_est, R_gt, t_gt, pts) -> np.ndarray:
    """ADD of N poses: rotations (N, 3, 3), translations (N, 3) -> (N,) errors."""
    R_est, t_est, R_gt, t_gt = _pose_pairs(R_est, t_est, R_gt, t_gt)
    pts = _points(pts)
    diff = np.einsum("pj,nij->npi", pts, R_est - R_gt) + (t_est - t_gt)[:, None, :]
    return np.linalg.norm(diff, axis=-1).mean(axis=1)


def adi_batch(R_est, t_est, R_gt, t_gt, pts) -> np.ndarray:
    """ADI of N poses: rotations (N, 3, 3), translations (N, 3) -> (N,) errors."""
    R_est, t_est, R_gt, t_gt = _pose_pairs(R_est, t_est, R_gt, t_gt)
    pts = _points(pts)
    # Moving both clouds by the inverse estimated pose keeps every distance and turns the estimated cloud
    # into the model itself, so one KD-tree of the model serves all N poses.
    tree = cKDTree(pts)
    rel_R = np.einsum("nji,njk->nik", R_est, R_gt)  # R_est^T R_gt
    rel_t = np.einsum("nji,nj->ni", R_est, t_gt - t_est)
    out = np.empty(len(R_est))
    for i in range(len(R_est)):
        out[i] = np.mean(tree.query(pts @ rel_R[i].T + rel_t[i], k=1)[0])
    return out


def add_s_error(R_est, t_est, R_gt, t_gt, pts, symmetric: bool) -> float:
    """ADD(-S) error: ADI for a symmetric object, ADD otherwise."""
    return (adi if symmetric else add)(R_est, t_est, R_gt, t_gt, pts)


def add_s_error_batch(R_est, t_est, R_gt, t_gt, pts, symmetric: bool) -> np.ndarray:
    """ADD(-S) errors (N,) of N poses."""
    return (adi_batch if symmetric else add_batch)(R_est, t_est, R_gt, t_gt, pts)


def is_pose_correct(errors, diameter: float, threshold: float = 0.1) -> np.ndarray | bool:
    """``error < threshold * diameter`` (the paper: correct when below 10% of the model diameter)."""
    if not (np.isfinite(diameter) and diameter > 0):
        raise ValueError(f"diameter={diameter}: expected a positive model diameter (same unit as the errors)")
    if not threshold > 0:
        raise ValueError(f"threshold={threshold}: expected a positive fraction of the diameter")
    errors = np.asarray(errors, dtype=np.float64)
    if np.any(np.isnan(errors)):
        raise ValueError("errors: contain NaN")
    ok = errors < threshold * diameter
    return bool(ok) if ok.ndim == 0 else ok


def add_s_correct(
    R_est, t_est, R_gt, t_gt, pts, diameter: float, symmetric: bool, threshold: float = 0.1
) -> bool:
    """Whether a pose is correct under ADD(-S) at ``threshold`` (default 10%) of the diameter."""
    return bool(is_pose_correct(add_s_error(R_est, t_est, R_gt, t_gt, pts, symmetric), diameter, threshold))


def add_s_correct_batch(
    R_est, t_est, R_gt, t_gt, pts, diameter: float, symmetric: bool, threshold: float = 0.1
) -> np.ndarray:
    """Boolean (N,) ADD(-S) correctness of N poses."""
    correct = is_pose_correct(
        add_s_error_batch(R_est, t_est, R_gt, t_gt, pts, symmetric), diameter, threshold
    )
    return np.asarray(correct)


def accuracy_percent(correct) -> float:
    """Percentage of True entries (the paper's ADD(-S) score of one object)."""
    correct = np.asarray(correct, dtype=bool)
    if correct.size == 0:
        raise ValueError("correct: expected at least one pose to score")
    return float(100.0 * correct.mean())
