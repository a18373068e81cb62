"""decode_pose and rotation_from_6d always return a rotation; degenerate 6D input is flagged (issue 11: 8)."""

from __future__ import annotations

import pytest
import torch

from cov2pose.models import build_head
from cov2pose.pose import decode_pose, rotation_from_6d, valid_6d

DTYPES = [torch.float32, torch.float64]


def assert_rotations(R):
    eye = torch.eye(3, dtype=R.dtype).expand(R.shape)
    atol = 1e-5 if R.dtype == torch.float32 else 1e-12
    torch.testing.assert_close(R.mT @ R, eye, atol=atol, rtol=0)
    torch.testing.assert_close(
        torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=R.dtype), atol=atol, rtol=0
    )


def gram_schmidt_by_qr(u, v):
    """Independent truth: Q of the QR decomposition of [u v], columns signed so that diag(R) > 0."""
    Q, Rq = torch.linalg.qr(torch.stack((u, v), dim=-1))
    Q = Q * torch.sign(torch.diagonal(Rq, dim1=-2, dim2=-1))[..., None, :]
    return torch.cat((Q, torch.linalg.cross(Q[..., 0], Q[..., 1], dim=-1)[..., None]), dim=-1)


@pytest.mark.parametrize("dtype", DTYPES)
def test_degenerate_6d_gives_a_flagged_rotation_with_finite_gradients(dtype):
    x, y = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]
    cases = {
        "u = v = 0": ([0.0, 0, 0], [0.0, 0, 0]),
        "u = 0": ([0.0, 0, 0], [0.3, -2.0, 0.5]),
        "v = 0": ([0.2, 0.4, -1.0], [0.0, 0, 0]),
        "u parallel v": ([0.2, 0.4, -1.0], [-0.4, -0.8, 2.0]),
        "u = e_x, v = 2 e_x": (x, [2.0, 0, 0]),
        "tiny u": ([1e-30, 0, 0], y),
    }
    u = torch.tensor([c[0] for c in cases.values()], dtype=dtype, requires_grad=True)
    v = torch.tensor([c[1] for c in cases.values()], dtype=dtype, requires_grad=True)
    R = rotation_from_6d(u, v)
    assert_rotations(R)
    assert not valid_6d(u, v).any()
    torch.testing.assert_close(R[0], torch.eye(3, dtype=dtype))  # the documented fallback: identity
    torch.testing.assert_close(R[4], torch.eye(3, dtype=dtype))
    (R * torch.randn(R.shape, dtype=dtype)).sum().backward()
    assert torch.isfinite(u.grad).all() and torch.isfinite(v.grad).all()


@pytest.mark.parametrize("dtype", DTYPES)
def test_regular_6d_is_gram_schmidt_and_valid(dtype):
    g = torch.Generator().manual_seed(0)
    u, v = torch.randn(50, 3, generator=g, dtype=dtype), torch.randn(50, 3, generator=g, dtype=dtype)
    assert valid_6d(u, v).all()
    torch.testing.assert_close(rotation_from_6d(u, v), gram_schmidt_by_qr(u, v), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("dtype", DTYPES)
def test_decode_of_isotropic_spd_matrices_is_a_rotation(dtype):
    S = torch.stack([torch.eye(4), 1e-4 * torch.eye(4), torch.diag(torch.tensor([2.0, 1.0, 3.0, 0.5]))]).to(
        dtype
    )
    S = S.requires_grad_(True)
    R, t, u, v = decode_pose(S)
    assert_rotations(R)
    assert not valid_6d(u, v).any()
    R.sum().backward()
    assert torch.isfinite(S.grad).all()


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("kind", ["zero", "constant", "identity"])
def test_near_isotropic_feature_maps_through_the_head_give_rotations(kind, dtype):
    torch.manual_seed(0)
    head = build_head("spd", (16, 4, 4), dtype=dtype)
    if kind == "zero":
        features = torch.zeros(2, 16, 4, 4)
    elif kind == "constant":
        features = torch.full((2, 16, 4, 4), 3.0)
    else:  # channel i lights position i: a covariance proportional to a centring matrix
        features = torch.eye(16).reshape(1, 16, 4, 4).repeat(2, 1, 1, 1)
    out = head(features.requires_grad_(True))
    assert_rotations(out["R"])
    assert out["valid"].shape == (2,) and out["valid"].dtype == torch.bool
    if kind != "identity":
        assert not out["valid"].any()  # an isotropic output has no orientation: flagged
    out["R"].sum().backward()
    assert torch.isfinite(features.grad).all()
