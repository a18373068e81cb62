from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from cov2pose import pose

# absolute tolerance of a result of unit size, per dtype
TOL = {torch.float32: 1e-5, torch.float64: 1e-11}


def scipy_rotations(n, seed):
    return Rotation.random(n, random_state=seed)


def assert_in_so3(R, atol):
    eye = torch.eye(3, dtype=R.dtype).expand(R.shape)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye, atol=atol, rtol=0)
    torch.testing.assert_close(
        torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=R.dtype), atol=atol, rtol=0
    )


def test_rotation_from_6d_recovers_rotation_from_its_columns(dtype):
    R = torch.as_tensor(scipy_rotations(50, 0).as_matrix(), dtype=dtype)
    u, v = pose.rotation_to_6d(R)
    torch.testing.assert_close(pose.rotation_from_6d(u, v), R, atol=TOL[dtype], rtol=0)


def test_rotation_from_6d_gives_so3_for_arbitrary_vectors_and_batch_dims(dtype):
    g = torch.Generator().manual_seed(1)
    u = 3 * torch.randn(4, 5, 3, generator=g, dtype=dtype)
    v = 3 * torch.randn(4, 5, 3, generator=g, dtype=dtype)
    R = pose.rotation_from_6d(u, v)
    assert R.shape == (4, 5, 3, 3)
    assert_in_so3(R, 10 * TOL[dtype])
    # Gram-Schmidt semantics: first column along u, second in span(u, v) on v's side
    b1 = u / u.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(R[..., 0], b1, atol=10 * TOL[dtype], rtol=0)
    assert bool(((R[..., 1] * v).sum(-1) > 0).all())
    n = torch.linalg.cross(u, v, dim=-1)
    torch.testing.assert_close((R[..., 1] * n).sum(-1), torch.zeros(4, 5, dtype=dtype), atol=1e-4, rtol=0)


def test_rotation_from_6d_is_finite_for_degenerate_input():
    u = torch.zeros(2, 3, dtype=torch.float64, requires_grad=True)
    v = torch.tensor([[1.0, 0, 0], [0, 0, 0]], dtype=torch.float64, requires_grad=True)
    R = pose.rotation_from_6d(u, v)
    R.sum().backward()
    assert torch.isfinite(R).all() and torch.isfinite(u.grad).all() and torch.isfinite(v.grad).all()


def test_rotation_from_6d_gradcheck():
    g = torch.Generator().manual_seed(2)
    u = torch.randn(3, 3, generator=g, dtype=torch.float64, requires_grad=True)
    v = torch.randn(3, 3, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(pose.rotation_from_6d, (u, v))


def test_quaternion_to_rotation_matches_scipy(dtype):
    rot = scipy_rotations(40, 3)
    q_xyzw = rot.as_quat()
    q = torch.as_tensor(np.concatenate([q_xyzw[:, 3:], q_xyzw[:, :3]], axis=1), dtype=dtype)
    expected = torch.as_tensor(rot.as_matrix(), dtype=dtype)
    torch.testing.assert_close(pose.quaternion_to_rotation(q), expected, atol=TOL[dtype], rtol=0)
    torch.testing.assert_close(pose.quaternion_to_rotation(2.5 * q), expected, atol=TOL[dtype], rtol=0)


def test_rotation_to_quaternion_round_trip_including_half_turns(dtype):
    rot = scipy_rotations(40, 4)
    half_turns = Rotation.from_rotvec(math.pi * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.6, 0.8, 0]]))
    near_half = Rotation.from_rotvec((math.pi - 1e-7) * np.array([[0.0, 0.6, 0.8]]))
    all_rot = Rotation.concatenate([rot, half_turns, near_half, Rotation.identity(1)])
    R = torch.as_tensor(all_rot.as_matrix(), dtype=dtype)
    q = pose.rotation_to_quaternion(R)
    torch.testing.assert_close(q.norm(dim=-1), torch.ones(len(R), dtype=dtype), atol=TOL[dtype], rtol=0)
    assert bool((q[:, 0] >= 0).all())
    torch.testing.assert_close(pose.quaternion_to_rotation(q), R, atol=10 * TOL[dtype], rtol=0)
    # same rotation as scipy's quaternion up to sign
    ref = all_rot.as_quat()
    ref = torch.as_tensor(np.concatenate([ref[:, 3:], ref[:, :3]], axis=1), dtype=dtype)
    torch.testing.assert_close(
        (q * ref).sum(-1).abs(), torch.ones(len(R), dtype=dtype), atol=TOL[dtype], rtol=0
    )


def test_axis_angle_round_trip_and_scipy(dtype):
    rot = scipy_rotations(30, 5)
    rotvec = torch.as_tensor(rot.as_rotvec(), dtype=dtype)
    R = pose.rotation_from_axis_angle(rotvec)
    torch.testing.assert_close(R, torch.as_tensor(rot.as_matrix(), dtype=dtype), atol=TOL[dtype], rtol=0)
    torch.testing.assert_close(pose.rotation_to_axis_angle(R), rotvec, atol=100 * TOL[dtype], rtol=0)


def test_axis_angle_gradient_finite_at_zero():
    w = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    R = pose.rotation_from_axis_angle(w)
    torch.testing.assert_close(R, torch.eye(3, dtype=torch.float64))
    # d/dw of R at 0 is skew(e_i); check the (2,1) entry, which is +w_x
    R[2, 1].backward()
    torch.testing.assert_close(w.grad, torch.tensor([1.0, 0, 0], dtype=torch.float64))


def test_random_rotation_in_so3():
    R = pose.random_rotation(7, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert R.shape == (7, 2, 3, 3)
    assert_in_so3(R, 1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-6, 0.3, 1.0, 2.0, 3.0, math.pi - 1e-6, math.pi])
def test_geodesic_distance_closed_form_rotation_about_axis(dtype, angle):
    g = torch.Generator().manual_seed(6)
    axis = torch.randn(5, 3, generator=g, dtype=torch.float64)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    R1 = pose.random_rotation(5, generator=g, dtype=torch.float64)
    R2 = R1 @ pose.rotation_from_axis_angle(angle * axis)
    d = pose.geodesic_distance(R1.to(dtype), R2.to(dtype))
    atol = 1e-3 if dtype == torch.float32 else 1e-12
    if dtype == torch.float32 and angle > 3.0:
        atol = 3e-3  # near pi float32 sin(theta) is ~1e-7 in absolute terms: loses the last digits
    torch.testing.assert_close(d, torch.full((5,), angle, dtype=dtype), atol=atol, rtol=0)
    # symmetric in its arguments
    torch.testing.assert_close(pose.geodesic_distance(R2.to(dtype), R1.to(dtype)), d, atol=atol, rtol=0)


def test_geodesic_distance_accurate_for_tiny_angles_where_arccos_fails():
    axis = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    R = pose.rotation_from_axis_angle(1e-9 * axis)
    eye = torch.eye(3, dtype=torch.float64)
    torch.testing.assert_close(
        pose.geodesic_distance(eye, R), torch.tensor(1e-9, dtype=torch.float64), rtol=1e-6, atol=0
    )


@pytest.mark.parametrize("angle", [0.0, math.pi])
def test_geodesic_distance_gradient_finite_at_zero_and_pi(angle):
    g = torch.Generator().manual_seed(7)
    R_gt = pose.random_rotation(4, generator=g, dtype=torch.float64)
    axis = torch.tensor([0.0, 0.6, 0.8], dtype=torch.float64)
    R = (R_gt @ pose.rotation_from_axis_angle(angle * axis)).requires_grad_(True)
    d = pose.geodesic_distance(R, R_gt)
    d.sum().backward()
    assert torch.isfinite(R.grad).all()
    torch.testing.assert_close(d, torch.full((4,), angle, dtype=torch.float64), atol=1e-7, rtol=0)


def test_geodesic_distance_gradient_matches_finite_differences_in_angle():
    # d(theta)/d(phi) along R2 = R1 exp(phi * axis) is exactly 1 for 0 < theta < pi
    axis = torch.tensor([1.0, 2.0, 2.0], dtype=torch.float64) / 3
    R1 = pose.random_rotation(generator=torch.Generator().manual_seed(8), dtype=torch.float64)
    for phi0 in (1e-4, 0.7, 2.9):
        phi = torch.tensor(phi0, dtype=torch.float64, requires_grad=True)
        d = pose.geodesic_distance(R1, R1 @ pose.rotation_from_axis_angle(phi * axis))
        (grad,) = torch.autograd.grad(d, phi)
        torch.testing.assert_close(grad, torch.tensor(1.0, dtype=torch.float64), atol=1e-8, rtol=0)


def test_geodesic_distance_gradcheck_away_from_kinks():
    g = torch.Generator().manual_seed(9)
    R1 = pose.random_rotation(3, generator=g, dtype=torch.float64).requires_grad_(True)
    R2 = pose.random_rotation(3, generator=g, dtype=torch.float64)
    assert torch.autograd.gradcheck(pose.geodesic_distance, (R1, R2))


@pytest.mark.parametrize(
    ("fn", "args", "match"),
    [
        (pose.rotation_from_6d, (torch.zeros(2, 4), torch.zeros(2, 3)), r"\(\.\.\., 3\)"),
        (pose.geodesic_distance, (torch.zeros(3, 3), torch.zeros(3, 4)), r"\(\.\.\., 3, 3\)"),
        (pose.quaternion_to_rotation, (torch.zeros(3),), r"\(\.\.\., 4\)"),
        (pose.rotation_to_quaternion, (torch.zeros(9),), r"\(\.\.\., 3, 3\)"),
    ],
)
def test_bad_shapes_raise_value_error_naming_expected_shape(fn, args, match):
    with pytest.raises(ValueError, match=match):
        fn(*args)


def test_zero_quaternion_is_rejected():
    with pytest.raises(ValueError, match="zero quaternion"):
        pose.quaternion_to_rotation(torch.zeros(2, 4))
