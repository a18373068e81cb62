"""Covariance pooling against explicit loops over the paper's eq. 4."""

from __future__ import annotations

import pytest
import torch

from cov2pose.spd import channel_covariance, spatial_covariance, token_covariance


def loop_spatial_covariance(features: torch.Tensor) -> torch.Tensor:
    """Eq. 4 literally: X_i the i-th flattened channel, mu their mean, sum of outer products / (C - 1)."""
    batch, channels = features.shape[:2]
    out = []
    for b in range(batch):
        rows = [features[b, i].reshape(-1) for i in range(channels)]
        mu = sum(rows) / channels
        sigma = sum(torch.outer(r - mu, r - mu) for r in rows) / (channels - 1)
        out.append(sigma)
    return torch.stack(out)


def loop_channel_covariance(features: torch.Tensor) -> torch.Tensor:
    batch, channels, height, width = features.shape
    out = torch.zeros(batch, channels, channels, dtype=features.dtype)
    for b in range(batch):
        flat = features[b].reshape(channels, -1)
        means = [flat[i].sum() / flat.shape[1] for i in range(channels)]
        for i in range(channels):
            for j in range(channels):
                out[b, i, j] = sum(
                    (flat[i, k] - means[i]) * (flat[j, k] - means[j]) for k in range(flat.shape[1])
                ) / (flat.shape[1] - 1)
    return out


def loop_token_covariance(tokens: torch.Tensor) -> torch.Tensor:
    batch, count, dim = tokens.shape
    out = []
    for b in range(batch):
        columns = [tokens[b, :, d] for d in range(dim)]  # each column: one sample of the T token variables
        mu = sum(columns) / dim
        out.append(sum(torch.outer(c - mu, c - mu) for c in columns) / (dim - 1))
    return torch.stack(out)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_spatial_covariance_matches_eq4_loop(dtype):
    features = torch.randn(2, 5, 3, 4, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    result = spatial_covariance(features.to(dtype))
    assert result.shape == (2, 12, 12) and result.dtype == dtype
    tol = 1e-12 if dtype == torch.float64 else 1e-5
    torch.testing.assert_close(result.double(), loop_spatial_covariance(features), rtol=tol, atol=tol)
    assert torch.equal(result, result.mT)


def test_spatial_covariance_rank_is_channels_minus_one():
    features = torch.randn(1, 4, 3, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    eigenvalues = torch.linalg.eigvalsh(spatial_covariance(features))[0]
    assert int((eigenvalues > 1e-10).sum()) == 3


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_channel_covariance_matches_loop(dtype):
    features = torch.randn(2, 3, 2, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    result = channel_covariance(features.to(dtype))
    assert result.shape == (2, 3, 3)
    tol = 1e-12 if dtype == torch.float64 else 1e-5
    torch.testing.assert_close(result.double(), loop_channel_covariance(features), rtol=tol, atol=tol)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_token_covariance_matches_loop(dtype):
    tokens = torch.randn(2, 5, 7, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    result = token_covariance(tokens.to(dtype))
    assert result.shape == (2, 5, 5)
    tol = 1e-12 if dtype == torch.float64 else 1e-5
    torch.testing.assert_close(result.double(), loop_token_covariance(tokens), rtol=tol, atol=tol)


def test_covariances_accept_extra_batch_dims_and_backpropagate():
    features = torch.randn(2, 3, 4, 2, 2, dtype=torch.float64, requires_grad=True)
    sigma = spatial_covariance(features)
    assert sigma.shape == (2, 3, 4, 4)
    torch.testing.assert_close(sigma[1, 2], spatial_covariance(features[1, 2:3])[0])
    assert torch.autograd.gradcheck(spatial_covariance, (features,))


@pytest.mark.parametrize(
    "fn, bad",
    [
        (spatial_covariance, torch.randn(3, 4)),
        (spatial_covariance, torch.randn(2, 1, 3, 3)),
        (channel_covariance, torch.randn(2, 3, 1, 1)),
        (token_covariance, torch.randn(5)),
        (token_covariance, torch.randn(2, 5, 1)),
        (spatial_covariance, torch.ones(2, 3, 2, 2, dtype=torch.int64)),
    ],
)
def test_bad_shapes_raise_value_error(fn, bad):
    with pytest.raises(ValueError, match="expected|need at least"):
        fn(bad)
