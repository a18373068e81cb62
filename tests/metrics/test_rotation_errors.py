from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cov2pose.metrics import (
    matrix_to_quaternion,
    quaternion_angle_deg,
    quaternion_to_matrix,
    rotation_error_deg,
    translation_error,
)


@pytest.mark.parametrize("angle_deg", [0.0, 1e-4, 0.5, 37.0, 90.0, 179.9, 180.0])
def test_rotation_error_is_the_angle_of_the_relative_rotation(angle_deg):
    R_gt = Rotation.random(random_state=0).as_matrix()
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    R_est = R_gt @ Rotation.from_rotvec(np.radians(angle_deg) * axis).as_matrix()
    assert rotation_error_deg(R_est, R_gt) == pytest.approx(angle_deg, abs=1e-6)


def test_rotation_and_translation_errors_batch():
    R = Rotation.random(4, random_state=1).as_matrix()
    np.testing.assert_allclose(rotation_error_deg(R, R), 0.0, atol=1e-6)
    t = np.zeros((4, 3))
    np.testing.assert_allclose(translation_error(t + [3, 4, 0], t), 5.0)
    assert translation_error(np.ones((3, 1)), np.zeros(3)) == pytest.approx(np.sqrt(3))


def test_quaternions_against_scipy_and_closed_form():
    q_xyzw = Rotation.random(10, random_state=2).as_quat()
    q = np.roll(q_xyzw, 1, axis=-1)  # scalar-first
    np.testing.assert_allclose(quaternion_to_matrix(q), Rotation.from_quat(q_xyzw).as_matrix(), atol=1e-12)
    back = matrix_to_quaternion(quaternion_to_matrix(q))
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=-1)), 1.0, atol=1e-12)
    assert np.all(back[:, 0] >= 0)
    # 180-degree rotations (w = 0) are where naive conversions break
    for axis in np.eye(3):
        R = Rotation.from_rotvec(np.pi * axis).as_matrix()
        np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(R)), R, atol=1e-12)
    theta = 0.7
    np.testing.assert_allclose(
        quaternion_to_matrix([np.cos(theta / 2), 0, 0, np.sin(theta / 2)]),
        [[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]],
        atol=1e-12,
    )


def test_quaternion_angle_is_sign_invariant_and_matches_the_matrix_angle():
    q1, q2 = np.roll(Rotation.random(2, random_state=3).as_quat(), 1, axis=-1)
    angle = quaternion_angle_deg(q1, q2)
    assert quaternion_angle_deg(q1, -q2) == pytest.approx(angle)
    assert angle == pytest.approx(
        rotation_error_deg(quaternion_to_matrix(q1), quaternion_to_matrix(q2)), abs=1e-6
    )
    assert quaternion_angle_deg(2 * q1, q1) == pytest.approx(0.0, abs=1e-5)
    with pytest.raises(ValueError, match="zero quaternion"):
        quaternion_angle_deg(np.zeros(4), q1)
