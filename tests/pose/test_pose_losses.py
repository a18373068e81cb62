from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.linalg import logm
from scipy.spatial.transform import Rotation

from cov2pose.pose import (
    decode_pose,
    encode_pose,
    log_tangent_loss,
    orthonormality_regularizer,
    pose_loss,
    random_rotation,
    rotation_from_6d,
)


def predictions(n, seed, dtype):
    g = torch.Generator().manual_seed(seed)
    u = torch.randn(n, 3, generator=g, dtype=torch.float64)
    v = torch.randn(n, 3, generator=g, dtype=torch.float64)
    R = rotation_from_6d(u, v)
    t = torch.randn(n, 3, generator=g, dtype=torch.float64)
    R_gt = random_rotation(n, generator=g, dtype=torch.float64)
    t_gt = torch.randn(n, 3, generator=g, dtype=torch.float64)
    return [x.to(dtype) for x in (R, t, u, v, R_gt, t_gt)]


def test_pose_loss_parts_equal_independent_computations(dtype):
    R, t, u, v, R_gt, t_gt = predictions(10, 0, dtype)
    out = pose_loss(R, t, u, v, R_gt, t_gt, weight=0.25)
    Rn, R_gtn = R.double().numpy(), R_gt.double().numpy()
    rot = np.mean([Rotation.from_matrix(a.T @ b).magnitude() for a, b in zip(Rn, R_gtn, strict=True)])
    trans = np.mean(np.linalg.norm(t.double().numpy() - t_gt.double().numpy(), axis=1))
    un, vn = u.double().numpy(), v.double().numpy()
    reg = np.mean(
        np.sum(un * vn, 1) ** 2
        + (np.linalg.norm(un, axis=1) - 1) ** 2
        + (np.linalg.norm(vn, axis=1) - 1) ** 2
    )
    rtol = 1e-5 if dtype == torch.float32 else 1e-12
    np.testing.assert_allclose(float(out["rotation"]), rot, rtol=rtol)
    np.testing.assert_allclose(float(out["translation"]), trans, rtol=rtol)
    np.testing.assert_allclose(float(out["regularizer"]), reg, rtol=rtol)
    np.testing.assert_allclose(float(out["loss"]), rot + trans + 0.25 * reg, rtol=rtol)
    assert all(v.ndim == 0 and v.dtype == dtype for v in out.values())


def test_translation_weight_scales_only_the_translation_term():
    R, t, u, v, R_gt, t_gt = predictions(6, 3, torch.float64)
    paper = pose_loss(R, t, u, v, R_gt, t_gt, weight=0.1)
    weighted = pose_loss(R, t, u, v, R_gt, t_gt, weight=0.1, translation_weight=4.0)
    for part in ("rotation", "translation", "regularizer"):  # logged unweighted, as before
        torch.testing.assert_close(weighted[part], paper[part])
    expected = paper["rotation"] + 4.0 * paper["translation"] + 0.1 * paper["regularizer"]
    torch.testing.assert_close(weighted["loss"], expected)
    torch.testing.assert_close(
        paper["loss"], paper["rotation"] + paper["translation"] + 0.1 * paper["regularizer"]
    )


def test_default_weight_is_paper_lambda():
    R, t, u, v, R_gt, t_gt = predictions(4, 1, torch.float64)
    out = pose_loss(R, t, u, v, R_gt, t_gt)
    torch.testing.assert_close(out["loss"], out["rotation"] + out["translation"] + 1e-3 * out["regularizer"])


def test_regularizer_zero_for_orthonormal_and_closed_form_otherwise():
    R = random_rotation(6, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    torch.testing.assert_close(
        orthonormality_regularizer(R[..., 0], R[..., 1]), torch.zeros(6, dtype=torch.float64)
    )
    u = torch.tensor([2.0, 0, 0], dtype=torch.float64)
    v = torch.tensor([1.0, 1.0, 0], dtype=torch.float64)
    # <u,v>^2 = 4, (|u|-1)^2 = 1, (|v|-1)^2 = (sqrt2 - 1)^2
    torch.testing.assert_close(
        orthonormality_regularizer(u, v), torch.tensor(5 + (2**0.5 - 1) ** 2, dtype=torch.float64)
    )


def test_pose_loss_gradients_finite_at_zero_error_through_the_decoder(dtype):
    g = torch.Generator().manual_seed(3)
    R_gt = random_rotation(5, generator=g, dtype=dtype)
    t_gt = torch.rand(5, 3, generator=g, dtype=torch.float64).to(dtype)
    S = encode_pose(R_gt, t_gt).requires_grad_(True)
    out = pose_loss(*decode_pose(S), R_gt, t_gt)
    out["loss"].backward()
    assert torch.isfinite(S.grad).all()
    assert float(out["loss"].detach()) < (1e-3 if dtype == torch.float32 else 1e-10)


def test_pose_loss_gradients_finite_at_zero_error_direct_inputs():
    R_gt = random_rotation(3, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    t_gt = torch.zeros(3, 3, dtype=torch.float64)
    R = R_gt.clone().requires_grad_(True)
    t = t_gt.clone().requires_grad_(True)
    u = R_gt[..., 0].clone().requires_grad_(True)
    v = R_gt[..., 1].clone().requires_grad_(True)
    pose_loss(R, t, u, v, R_gt, t_gt)["loss"].backward()
    for x in (R, t, u, v):
        assert torch.isfinite(x.grad).all()


def test_pose_loss_gradcheck_away_from_zero_error():
    R, t, u, v, R_gt, t_gt = predictions(3, 5, torch.float64)

    def total(S):
        return pose_loss(*decode_pose(S), R_gt, t_gt)["loss"]

    A = torch.randn(3, 4, 4, generator=torch.Generator().manual_seed(6), dtype=torch.float64)
    S = (encode_pose(R, t) + 0.2 * A @ A.transpose(-1, -2)).requires_grad_(True)
    assert torch.autograd.gradcheck(total, (S,))


def test_translation_loss_gradient_is_unit_direction():
    t = torch.tensor([[3.0, 4.0, 0.0]], dtype=torch.float64, requires_grad=True)
    R = torch.eye(3, dtype=torch.float64)[None]
    out = pose_loss(R, t, R[..., 0], R[..., 1], R, torch.zeros(1, 3, dtype=torch.float64))
    out["translation"].backward()
    torch.testing.assert_close(t.grad, torch.tensor([[0.6, 0.8, 0.0]], dtype=torch.float64))


def test_log_tangent_loss_matches_scipy_logm(dtype):
    g = torch.Generator().manual_seed(7)
    R, t, *_ = predictions(4, 8, torch.float64)
    R_gt = random_rotation(4, generator=g, dtype=torch.float64)
    t_gt = torch.rand(4, 3, generator=g, dtype=torch.float64)
    Z, Z_gt = encode_pose(R, 0.3 * t), encode_pose(R_gt, t_gt)
    expected = np.mean(
        [np.sum((logm(a) - logm(b)).real ** 2) for a, b in zip(Z.numpy(), Z_gt.numpy(), strict=True)]
    )
    got = log_tangent_loss(Z.to(dtype), Z_gt.to(dtype))
    np.testing.assert_allclose(float(got), expected, rtol=1e-4 if dtype == torch.float32 else 1e-9)
    torch.testing.assert_close(log_tangent_loss(Z_gt, Z_gt), torch.tensor(0.0, dtype=torch.float64))


def test_log_tangent_loss_gradient_finite_at_zero_error_and_bad_shape():
    Z = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1).requires_grad_(True)
    log_tangent_loss(Z, torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)).backward()
    assert torch.isfinite(Z.grad).all()
    with pytest.raises(ValueError, match=r"\(\.\.\., 4, 4\)"):
        log_tangent_loss(torch.eye(4), torch.eye(3))


@pytest.mark.parametrize(
    "bad",
    [
        dict(R=torch.eye(4)),
        dict(t=torch.zeros(2, 2)),
        dict(u=torch.zeros(2, 4)),
    ],
)
def test_pose_loss_bad_shapes(bad):
    args = dict(
        R=torch.eye(3).expand(2, 3, 3),
        t=torch.zeros(2, 3),
        u=torch.zeros(2, 3),
        v=torch.zeros(2, 3),
        R_gt=torch.eye(3).expand(2, 3, 3),
        t_gt=torch.zeros(2, 3),
    )
    args.update(bad)
    with pytest.raises(ValueError, match="expected shape"):
        pose_loss(**args)
