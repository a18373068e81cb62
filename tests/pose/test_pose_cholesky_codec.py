from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.linalg import cholesky as scipy_cholesky

from cov2pose.pose import (
    cholesky_factor_to_pose,
    decode_pose,
    encode_pose,
    pose_to_cholesky_factor,
    random_rotation,
    rotation_from_axis_angle,
)

# absolute tolerance of a result of unit size, per dtype
TOL = {torch.float32: 1e-5, torch.float64: 1e-12}


def random_pose(n, seed, dtype, t_scale=1.0):
    g = torch.Generator().manual_seed(seed)
    R = random_rotation(n, generator=g, dtype=dtype)
    t = (t_scale * (2 * torch.rand(n, 3, generator=g, dtype=torch.float64) - 1)).to(dtype)
    return R, t


def test_encode_matches_eq9_layout_entry_by_entry(dtype):
    R, t = random_pose(6, 0, dtype)
    S = encode_pose(R, t)
    assert S.shape == (6, 4, 4) and S.dtype == dtype
    # independent truth: scipy's Cholesky of S recovers exactly the eq. 9 entries
    for b in range(6):
        L = scipy_cholesky(S[b].double().numpy(), lower=True)
        tx, ty, tz = t[b].double().numpy()
        u, v = R[b, :, 0].double().numpy(), R[b, :, 1].double().numpy()
        expected = np.array(
            [
                [np.exp(tx), 0, 0, 0],
                [u[0], np.exp(ty), 0, 0],
                [u[1], v[0], np.exp(tz), 0],
                [u[2], v[1], v[2], np.exp(-(tx + ty + tz))],
            ]
        )
        np.testing.assert_allclose(L, expected, atol=100 * TOL[dtype])


def test_encoded_matrix_is_spd_with_unit_determinant(dtype):
    R, t = random_pose(20, 1, dtype)
    S = encode_pose(R, t)
    torch.testing.assert_close(S, S.transpose(-1, -2), atol=0, rtol=0)
    assert bool((torch.linalg.eigvalsh(S.double()) > 0).all())
    # float32 rounding of S's entries perturbs its small eigenvalues, hence the det, relatively more
    atol = 1e-3 if dtype == torch.float32 else 1e-10
    torch.testing.assert_close(
        torch.linalg.det(S.double()), torch.ones(20, dtype=torch.float64), atol=atol, rtol=0
    )


def test_encode_decode_round_trip_with_batch_dims(dtype):
    R, t = random_pose(12, 2, dtype)
    R, t = R.reshape(3, 4, 3, 3), t.reshape(3, 4, 3)
    R_dec, t_dec, u, v = decode_pose(encode_pose(R, t))
    atol = 1e-5 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(R_dec, R, atol=atol, rtol=0)
    torch.testing.assert_close(t_dec, t, atol=atol, rtol=0)
    torch.testing.assert_close(u, R[..., :, 0], atol=atol, rtol=0)
    torch.testing.assert_close(v, R[..., :, 1], atol=atol, rtol=0)


def test_decoded_rotation_is_in_so3_for_any_spd_matrix(dtype):
    g = torch.Generator().manual_seed(3)
    A = torch.randn(30, 4, 6, generator=g, dtype=torch.float64)
    S = (A @ A.transpose(-1, -2) + 0.1 * torch.eye(4, dtype=torch.float64)).to(dtype)
    R, t, u, v = decode_pose(S)
    eye = torch.eye(3, dtype=dtype).expand(30, 3, 3)
    atol = 1e-5 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye, atol=atol, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(30, dtype=dtype), atol=atol, rtol=0)
    # the decoded raw u, v are NOT orthonormal here, but R's first column is along u
    torch.testing.assert_close(R[..., 0], u / u.norm(dim=-1, keepdim=True), atol=atol, rtol=0)


def test_factor_helpers_invert_each_other():
    g = torch.Generator().manual_seed(4)
    u, v, t = (torch.randn(5, 3, generator=g, dtype=torch.float64) for _ in range(3))
    L = pose_to_cholesky_factor(u, v, t)
    torch.testing.assert_close(
        torch.diagonal(L, dim1=-2, dim2=-1).prod(-1), torch.ones(5, dtype=torch.float64)
    )
    _, t2, u2, v2 = cholesky_factor_to_pose(L)
    torch.testing.assert_close(t2, t)
    torch.testing.assert_close(u2, u)
    torch.testing.assert_close(v2, v)


def test_small_pose_change_gives_small_spd_change():
    # ||dS|| <= 2 ||L||_2 ||dL||_F + ||dL||_F^2 with ||dL||_F <= e^max|t| * |dt| terms + |du| + |dv|
    R, t = random_pose(16, 5, torch.float64)
    g = torch.Generator().manual_seed(6)
    for eps in (1e-2, 1e-4, 1e-6):
        dR = rotation_from_axis_angle(eps * torch.randn(16, 3, generator=g, dtype=torch.float64))
        dt = eps * torch.randn(16, 3, generator=g, dtype=torch.float64)
        R2, t2 = R @ dR, t + dt
        L1 = pose_to_cholesky_factor(R[..., 0], R[..., 1], t)
        S1, S2 = encode_pose(R, t), encode_pose(R2, t2)
        t_all = torch.cat((t, -t.sum(-1, keepdim=True)), -1)
        t2_all = torch.cat((t2, -t2.sum(-1, keepdim=True)), -1)
        exp_bound = torch.exp(torch.maximum(t_all.abs(), t2_all.abs()).max(-1).values)
        dL_bound = exp_bound * (t_all - t2_all).norm(dim=-1) + (R - R2)[..., :2].flatten(-2).norm(dim=-1)
        S_bound = 2 * torch.linalg.matrix_norm(L1, ord=2) * dL_bound + dL_bound**2
        dS = torch.linalg.matrix_norm(S1 - S2)
        assert bool((dS <= S_bound * (1 + 1e-9)).all())
        assert bool((dS > 0).all())


def test_small_spd_change_gives_small_pose_change():
    # first-order Cholesky perturbation bound (Sun 1991):
    # ||dL||_F <= 2^-1/2 ||L||_2 ||S^-1||_2 ||dS||_F (+ O(||dS||^2)), checked with a factor 2 slack
    R, t = random_pose(16, 7, torch.float64)
    S = encode_pose(R, t)
    L = torch.linalg.cholesky(S)
    g = torch.Generator().manual_seed(8)
    for eps in (1e-3, 1e-5, 1e-7):
        E = torch.randn(16, 4, 4, generator=g, dtype=torch.float64)
        dS = eps * (E + E.transpose(-1, -2)) / 2
        R2, t2, u2, v2 = decode_pose(S + dS)
        _, _, u1, v1 = decode_pose(S)
        dS_norm = torch.linalg.matrix_norm(dS)
        bound = (
            2
            * 2**-0.5
            * torch.linalg.matrix_norm(L, ord=2)
            * torch.linalg.matrix_norm(torch.linalg.inv(S), ord=2)
            * dS_norm
        )
        d_uv = torch.cat((u2 - u1, v2 - v1), -1).norm(dim=-1)
        min_diag = torch.diagonal(L, dim1=-2, dim2=-1).min(-1).values
        assert bool((d_uv <= bound).all())
        assert bool(((t2 - t).norm(dim=-1) <= 2 * bound / min_diag).all())
        # R = GS(u, v) is Lipschitz near orthonormal (u, v), about 3 |d(u, v)|, which the slack covers
        assert bool((torch.linalg.matrix_norm(R2 - R) <= bound).all())


def test_decode_pose_gradcheck_float64():
    R, t = random_pose(3, 9, torch.float64)
    g = torch.Generator().manual_seed(10)
    A = torch.randn(3, 4, 4, generator=g, dtype=torch.float64)
    # a generic SPD point (not exactly an encoded pose), so u, v are not orthonormal
    S = (encode_pose(R, t) + 0.3 * A @ A.transpose(-1, -2)).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda X: decode_pose(X), (S,))


def test_encode_pose_gradcheck_float64():
    R, t = random_pose(2, 11, torch.float64)
    assert torch.autograd.gradcheck(encode_pose, (R.requires_grad_(True), t.requires_grad_(True)))


def test_encode_pose_refuses_overflowing_translation():
    R, _ = random_pose(2, 14, torch.float32)
    with pytest.raises(ValueError, match="normalised"):
        encode_pose(R, torch.tensor([[500.0, 0, 0], [0, 0, 0]]))


def test_decode_pose_names_non_spd_batch_elements():
    R, t = random_pose(5, 12, torch.float64)
    S = encode_pose(R, t).clone()
    S[1] = -S[1]
    S[3] = torch.diag(torch.tensor([1.0, -1.0, 1.0, 1.0], dtype=torch.float64))
    with pytest.raises(ValueError, match=r"batch elements \[1, 3\] are not positive definite"):
        decode_pose(S)


def test_decode_pose_rejects_nan_and_asymmetric_input():
    R, t = random_pose(3, 13, torch.float64)
    S = encode_pose(R, t)
    bad = S.clone()
    bad[2, 0, 0] = float("nan")
    with pytest.raises(ValueError, match=r"\[2\] contain NaN"):
        decode_pose(bad)
    asym = S.clone()
    asym[0, 0, 3] += 5.0
    with pytest.raises(ValueError, match=r"\[0\] are not symmetric"):
        decode_pose(asym)


@pytest.mark.parametrize(
    ("fn", "args", "match"),
    [
        (decode_pose, (torch.eye(3),), r"\(\.\.\., 4, 4\)"),
        (encode_pose, (torch.eye(3), torch.zeros(2)), r"\(\.\.\., 3\)"),
        (encode_pose, (torch.eye(4), torch.zeros(3)), r"\(\.\.\., 3, 3\)"),
    ],
)
def test_bad_shapes_raise_value_error(fn, args, match):
    with pytest.raises(ValueError, match=match):
        fn(*args)
