"""The evaluation's rotation error of a symmetric object is taken up to its declared symmetries."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cov2pose.engine.inference.evaluation import _rotation_error_deg, render_report


def _about(axis: str, degrees: float) -> np.ndarray:
    return Rotation.from_euler(axis, degrees, degrees=True).as_matrix()


def test_a_turn_about_a_continuous_axis_is_no_error_but_a_tilt_is():
    R_gt = np.stack([np.eye(3), _about("x", 30.0)])
    R_pred = np.stack([_about("z", 90.0), _about("x", 30.0) @ _about("x", 20.0) @ _about("z", 123.0)])
    axis = {"discrete": [], "axis": [0.0, 0.0, 1.0]}
    assert _rotation_error_deg(R_pred, R_gt, None)[0] == pytest.approx(90.0, abs=1e-6)
    # up to the z axis: the twist is free, the 20 degree tilt about x remains
    np.testing.assert_allclose(_rotation_error_deg(R_pred, R_gt, axis), [0.0, 20.0], atol=1e-6)


def test_discrete_symmetries_take_the_closest_one():
    half_turn = _about("y", 180.0)
    R_gt = np.eye(3)[None]
    R_pred = (half_turn @ _about("x", 10.0))[None]
    symmetries = {"discrete": [half_turn.tolist()], "axis": None}
    assert _rotation_error_deg(R_pred, R_gt, None)[0] > 90.0
    assert _rotation_error_deg(R_pred, R_gt, symmetries)[0] == pytest.approx(10.0, abs=1e-6)


def test_the_report_marks_errors_taken_up_to_symmetry():
    row = {
        "count": 3,
        "add(-s)": 50.0,
        "auc_add-s": 60.0,
        "auc_add(-s)": 55.0,
        "rotation_error_deg_mean": 4.0,
        "rotation_error_deg_median": 3.0,
        "translation_error_mm_mean": 5.0,
        "translation_error_mm_median": 4.0,
        "depth_error_mm_mean": 2.0,
    }
    symmetric = {**row, "symmetric": True, "rotation_error_up_to_symmetry": True}
    per_object = {"1": {**row, "symmetric": False}, "2": symmetric}
    metrics = {"dataset": "synthetic", "split": "test", "kind": "bop", "per_object": per_object, "mean": row}
    report = render_report(metrics)
    assert "| 2* | 3 |" in report and "| 1 | 3 |" in report
    assert "rotation error up to the symmetries declared in models_info.json" in report


def test_without_symmetries_it_is_the_angle_of_the_relative_rotation():
    R_pred = Rotation.random(20, random_state=1).as_matrix()
    R_gt = Rotation.random(20, random_state=2).as_matrix()
    expected = np.degrees(Rotation.from_matrix(np.swapaxes(R_pred, 1, 2) @ R_gt).magnitude())  # scipy's truth
    for symmetries in (None, {"discrete": [], "axis": None}):
        np.testing.assert_allclose(_rotation_error_deg(R_pred, R_gt, symmetries), expected, atol=1e-6)
