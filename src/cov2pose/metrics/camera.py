"""Camera-pose metrics: PoseNet's median errors (Cambridge Landmarks) and the SPEED+ score.

Quaternions are scalar-first (w, x, y, z); translations/positions in metres.
"""

from __future__ import annotations

import numpy as np

from cov2pose.metrics.rotations import _as_float, quaternion_angle_deg

# SPEED+ (Kelvins / SPEC2021) zeroes errors below the calibration accuracy of the ground truth
SPEEDPLUS_TRANSLATION_ZERO = 2.173e-3  # normalised translation error, m/m
SPEEDPLUS_ROTATION_ZERO_DEG = 0.169  # degrees


def _pairs(t_est, q_est, t_gt, q_gt):
    t_est = np.atleast_2d(_as_float(t_est, "t_est", (3,)))
    t_gt = np.atleast_2d(_as_float(t_gt, "t_gt", (3,)))
    q_est = np.atleast_2d(_as_float(q_est, "q_est", (4,)))
    q_gt = np.atleast_2d(_as_float(q_gt, "q_gt", (4,)))
    n = len(t_gt)
    if n == 0 or not (len(t_est) == len(q_est) == len(q_gt) == n):
        raise ValueError(
            f"t_est, q_est, t_gt, q_gt: expected the same non-zero number of poses, got "
            f"{len(t_est)}, {len(q_est)}, {n}, {len(q_gt)}"
        )
    return t_est, q_est, t_gt, q_gt


def camera_pose_errors(t_est, q_est, t_gt, q_gt) -> tuple[float, float]:
    """PoseNet's (median position error in m, median rotation error in degrees) over N images.

    ``t_*``: (N, 3) camera positions; ``q_*``: (N, 4) orientations, sign-invariant (q ~ -q).
    """
    t_est, q_est, t_gt, q_gt = _pairs(t_est, q_est, t_gt, q_gt)
    e_t = np.linalg.norm(t_est - t_gt, axis=-1)
    e_r = np.atleast_1d(quaternion_angle_deg(q_est, q_gt))
    return float(np.median(e_t)), float(np.median(e_r))


def speedplus_score(q_est, t_est, q_gt, t_gt) -> dict[str, float]:
    """SPEED+ errors averaged over N images (Park et al.; SPNv2's definitions).

    Returns ``e_t`` mean ||t_gt - t_est|| (m), ``e_r`` mean 2 acos(|<q_est, q_gt>|) (degrees) and ``e_pose``
    mean of ||t_gt - t_est|| / ||t_gt|| (zeroed below 0.002173) plus the rotation error in radians (zeroed
    below 0.169 degrees).
    """
    t_est, q_est, t_gt, q_gt = _pairs(t_est, q_est, t_gt, q_gt)
    norm_gt = np.linalg.norm(t_gt, axis=-1)
    if np.any(norm_gt <= 0):
        raise ValueError("t_gt: a zero ground-truth translation cannot normalise the translation error")
    e_t = np.linalg.norm(t_gt - t_est, axis=-1)
    e_r_deg = np.atleast_1d(quaternion_angle_deg(q_est, q_gt))
    score_t = e_t / norm_gt
    score_t = np.where(score_t < SPEEDPLUS_TRANSLATION_ZERO, 0.0, score_t)
    score_r = np.where(e_r_deg < SPEEDPLUS_ROTATION_ZERO_DEG, 0.0, np.radians(e_r_deg))
    return {
        "e_t": float(e_t.mean()),
        "e_r": float(e_r_deg.mean()),
        "e_pose": float((score_t + score_r).mean()),
    }
