from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from cov2pose.pose import (
    decode_pose_euler,
    encode_pose_euler,
    euler_to_rotation,
    rotation_to_euler,
    wrap_angles,
)

# absolute tolerance of a result of unit size, per dtype
TOL = {torch.float32: 2e-5, torch.float64: 1e-11}


def angles_away_from_gimbal_lock(n, seed):
    rng = np.random.default_rng(seed)
    roll = rng.uniform(-math.pi, math.pi, n)
    pitch = rng.uniform(-1.3, 1.3, n)  # |pitch| <= 1.3 < pi/2
    yaw = rng.uniform(-math.pi, math.pi, n)
    return np.stack([roll, pitch, yaw], axis=1)


def test_convention_is_extrinsic_xyz_like_scipy(dtype):
    angles = angles_away_from_gimbal_lock(30, 0)
    expected = Rotation.from_euler("xyz", angles).as_matrix()  # lower case = extrinsic
    R = euler_to_rotation(torch.as_tensor(angles, dtype=dtype))
    torch.testing.assert_close(R, torch.as_tensor(expected, dtype=dtype), atol=TOL[dtype], rtol=0)


def test_rotation_to_euler_inverts_and_matches_scipy(dtype):
    angles = angles_away_from_gimbal_lock(30, 1)
    R = torch.as_tensor(Rotation.from_euler("xyz", angles).as_matrix(), dtype=dtype)
    got = rotation_to_euler(R)
    torch.testing.assert_close(got, torch.as_tensor(angles, dtype=dtype), atol=100 * TOL[dtype], rtol=0)


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
def test_rotation_to_euler_at_gimbal_lock_still_reproduces_rotation(pitch):
    R = torch.as_tensor(Rotation.from_euler("xyz", [0.4, pitch, -1.1]).as_matrix(), dtype=torch.float64)
    angles = rotation_to_euler(R)
    assert float(angles[0]) == 0.0
    torch.testing.assert_close(euler_to_rotation(angles), R, atol=1e-7, rtol=0)


def test_wrap_angles_ranges():
    a = torch.tensor([-1e-20, -math.pi, 0.0, 2 * math.pi, 7.0, -7.0], dtype=torch.float64)
    w = wrap_angles(a, "0..2pi")
    assert bool(((w >= 0) & (w < 2 * math.pi)).all())
    w2 = wrap_angles(a, "-pi..pi")
    assert bool(((w2 >= -math.pi) & (w2 < math.pi)).all())
    for wrapped in (w, w2):  # same angles modulo 2pi
        torch.testing.assert_close(torch.cos(wrapped), torch.cos(a))
        torch.testing.assert_close(torch.sin(wrapped), torch.sin(a), atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match="angle_range"):
        wrap_angles(a, "degrees")


@pytest.mark.parametrize("angle_range", ["0..2pi", "-pi..pi"])
def test_euler_encode_decode_round_trip(dtype, angle_range):
    angles = angles_away_from_gimbal_lock(25, 2)
    R = torch.as_tensor(Rotation.from_euler("xyz", angles).as_matrix(), dtype=dtype)
    t = torch.as_tensor(np.random.default_rng(3).uniform(-1, 1, (25, 3)), dtype=dtype)
    S = encode_pose_euler(R, t, angle_range=angle_range)
    assert S.shape == (25, 3, 3)
    assert bool((torch.linalg.eigvalsh(S.double()) > 0).all())
    R_dec, t_dec, ang = decode_pose_euler(S)
    torch.testing.assert_close(R_dec, R, atol=100 * TOL[dtype], rtol=0)
    torch.testing.assert_close(t_dec, t, atol=100 * TOL[dtype], rtol=0)
    expected_angles = wrap_angles(torch.as_tensor(angles, dtype=dtype), angle_range)
    torch.testing.assert_close(ang, expected_angles, atol=100 * TOL[dtype], rtol=0)


def test_euler_layout_matches_supplementary_c():
    angles = torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    t = torch.tensor([0.5, -0.4, 0.9], dtype=torch.float64)
    S = encode_pose_euler(euler_to_rotation(angles), t)
    e = torch.exp(angles)
    L = torch.tensor([[e[0], 0, 0], [t[0], e[1], 0], [t[1], t[2], e[2]]], dtype=torch.float64)
    torch.testing.assert_close(S, L @ L.T)


def test_decode_pose_euler_gradcheck_and_errors():
    A = torch.randn(2, 3, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    S = (A @ A.transpose(-1, -2) + 0.5 * torch.eye(3, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda X: decode_pose_euler(X), (S,))
    bad = S.detach().clone()
    bad[1] = -bad[1]
    with pytest.raises(ValueError, match=r"batch elements \[1\] are not positive definite"):
        decode_pose_euler(bad)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        decode_pose_euler(torch.eye(4))
