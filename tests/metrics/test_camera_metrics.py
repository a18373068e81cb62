from __future__ import annotations

import numpy as np
import pytest

from cov2pose.metrics import camera_pose_errors, speedplus_score


def _qz(angle_deg):
    a = np.radians(angle_deg)
    return np.array([np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)])


def test_camera_pose_errors_are_medians_and_sign_invariant():
    t_gt = np.zeros((5, 3))
    offsets = np.array([1.0, 3.0, 2.0, 10.0, 0.5])
    t_est = t_gt + offsets[:, None] * np.array([0.6, 0.8, 0.0])
    angles = np.array([2.0, 4.0, 1.0, 90.0, 3.0])
    q_gt = np.tile([1.0, 0, 0, 0], (5, 1))
    q_est = np.stack([_qz(a) for a in angles])
    q_est[1] *= -1  # q and -q: the same orientation
    e_t, e_r = camera_pose_errors(t_est, q_est, t_gt, q_gt)
    assert e_t == pytest.approx(np.median(offsets)) and e_r == pytest.approx(np.median(angles))
    with pytest.raises(ValueError, match="same non-zero number"):
        camera_pose_errors(t_est[:4], q_est, t_gt, q_gt)


def test_speedplus_score_by_hand():
    t_gt = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 5.0]])
    t_est = t_gt + [[0.01, 0.0, 0.0], [0.0, 0.3, 0.4]]  # normalised: 0.001 (zeroed) and 0.1
    q_gt = np.tile([1.0, 0, 0, 0], (2, 1))
    q_est = np.stack([_qz(10.0), -_qz(0.1)])  # 10 degrees, and 0.1 degree (zeroed below 0.169)
    s = speedplus_score(q_est, t_est, q_gt, t_gt)
    assert s["e_t"] == pytest.approx((0.01 + 0.5) / 2)
    assert s["e_r"] == pytest.approx((10.0 + 0.1) / 2)
    assert s["e_pose"] == pytest.approx(((0.0 + np.radians(10.0)) + (0.1 + 0.0)) / 2)
    assert set(s) == {"e_t", "e_r", "e_pose"}


def test_speedplus_thresholds_sit_exactly_where_published():
    t_gt = np.array([[0.0, 0.0, 1.0]])
    q = np.array([[1.0, 0, 0, 0]])
    below = speedplus_score(q, t_gt + [0.002172, 0, 0], q, t_gt)["e_pose"]
    above = speedplus_score(q, t_gt + [0.002174, 0, 0], q, t_gt)["e_pose"]
    assert below == 0.0 and above == pytest.approx(0.002174)
    assert speedplus_score(_qz(0.168)[None], t_gt, q, t_gt)["e_pose"] == 0.0
    assert speedplus_score(_qz(0.170)[None], t_gt, q, t_gt)["e_pose"] == pytest.approx(np.radians(0.170))
    with pytest.raises(ValueError, match="zero ground-truth translation"):
        speedplus_score(q, t_gt, q, np.zeros((1, 3)))
