"""Covariance pooling: second-order statistics of feature maps and tokens as SPD(-semidefinite) matrices."""

from __future__ import annotations

from torch import Tensor

from cov2pose.spd._checks import check_spd_dtype, sym

__all__ = ["channel_covariance", "spatial_covariance", "token_covariance"]


def _covariance_of_columns(samples: Tensor) -> Tensor:
    """(..., S, V): S samples of V variables -> (..., V, V) unbiased covariance, 1 / (S - 1)."""
    centered = samples - samples.mean(dim=-2, keepdim=True)
    return sym(centered.mT @ centered) / (samples.shape[-2] - 1)


def _check_features(features: Tensor, name: str) -> None:
    if not isinstance(features, Tensor) or features.ndim < 3 or not features.is_floating_point():
        shape = tuple(features.shape) if isinstance(features, Tensor) else type(features).__name__
        raise ValueError(f"{name}: expected a floating-point tensor of shape (..., C, H, W), got {shape}")
    check_spd_dtype(features, name)


def spatial_covariance(features: Tensor) -> Tensor:
    """Spatial covariance pooling, the paper's eq. 4: (..., C, H, W) -> (..., N, N) with N = H * W.

    The C channels are the samples and the N spatial positions the variables: with X_i the i-th flattened
    channel and mu the mean over channels, Sigma = 1 / (C - 1) sum_i (X_i - mu)^T (X_i - mu). Its rank is at
    most C - 1, so it is singular whenever C <= N.
    """
    _check_features(features, "spatial_covariance")
    if features.shape[-3] < 2:
        raise ValueError(
            f"spatial_covariance: need at least 2 channels (samples), got shape {tuple(features.shape)}"
        )
    return _covariance_of_columns(features.flatten(-2))


def channel_covariance(features: Tensor) -> Tensor:
    """Channel covariance (ablation B): (..., C, H, W) -> (..., C, C); the N positions are the samples."""
    _check_features(features, "channel_covariance")
    if features.shape[-1] * features.shape[-2] < 2:
        raise ValueError(
            "channel_covariance: need at least 2 spatial positions (samples), "
            f"got shape {tuple(features.shape)}"
        )
    return _covariance_of_columns(features.flatten(-2).mT)


def token_covariance(tokens: Tensor) -> Tensor:
    """Token covariance for ViT backbones: (..., T, D) -> (..., T, T).

    The same construction as ``spatial_covariance`` with the T tokens in place of the positions: the D feature
    dimensions are the samples, mean over D, 1 / (D - 1).
    """
    if not isinstance(tokens, Tensor) or tokens.ndim < 2 or not tokens.is_floating_point():
        shape = tuple(tokens.shape) if isinstance(tokens, Tensor) else type(tokens).__name__
        raise ValueError(
            f"token_covariance: expected a floating-point tensor of shape (..., T, D), got {shape}"
        )
    check_spd_dtype(tokens, "token_covariance")
    if tokens.shape[-1] < 2:
        raise ValueError(
            f"token_covariance: need at least 2 feature dimensions (samples), got {tuple(tokens.shape)}"
        )
    return _covariance_of_columns(tokens.mT)
