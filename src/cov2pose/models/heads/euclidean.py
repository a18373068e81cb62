"""Euclidean heads: ablation A (covariance -> MLP) and the first-order baseline (global average pool -> MLP).

Both regress 9 numbers [u (3), v (3), t (3)] and map (u, v) to SO(3) by Gram-Schmidt.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from cov2pose.models.heads.base import (
    PoseHead,
    PoseOutput,
    full_precision,
    init_pose_regressor,
    pool_size,
    split_pose_vector,
)
from cov2pose.spd import spatial_covariance


def _mlp(n_in: int, hidden: int, dtype: torch.dtype) -> nn.Sequential:
    last = nn.Linear(hidden, 9, dtype=dtype)
    init_pose_regressor(last)
    return nn.Sequential(nn.Linear(n_in, hidden, dtype=dtype), nn.ReLU(inplace=True), last)


class CovarianceMLPHead(PoseHead):
    """Ablation A: spatial covariance (B, N, N) -> its N (N + 1) / 2 upper-triangular entries -> 256 -> 9.

    For N = 289 the first layer alone has 41,905 x 256 = 10.7 M weights.
    """

    triu_flat_index: Tensor

    def __init__(
        self,
        n: int,
        hidden: int = 256,
        pool_to: tuple[int, int] | None = None,
        dtype: torch.dtype = torch.float32,
    ):
        super().__init__(dtype=dtype)
        self.n = n
        self.pool_to = pool_size(pool_to)
        rows, cols = torch.triu_indices(n, n)
        self.register_buffer("triu_flat_index", rows * n + cols, persistent=False)
        self.mlp = _mlp(n * (n + 1) // 2, hidden, dtype)

    def pool(self, features: Tensor) -> Tensor:
        self._check_input(features)
        with full_precision(features.device):
            features = features.to(self.dtype)
            if self.pool_to is not None:
                features = nn.functional.adaptive_avg_pool2d(features, self.pool_to)
            return spatial_covariance(features)

    def reduce(self, pooled: Tensor) -> Tensor:
        """(B, N, N) -> (B, 9)."""
        with full_precision(pooled.device):
            return self.mlp(pooled.flatten(-2)[..., self.triu_flat_index].to(self.dtype))

    def decode(self, reduced: Tensor) -> PoseOutput:
        return split_pose_vector(reduced)


class GlobalPoolMLPHead(PoseHead):
    """First-order baseline: global average pool (B, C) -> 256 -> 9.

    Averages a feature map over its positions, or ViT patch tokens over the tokens ("ViT + MLP" of
    supplementary F).
    """

    input_kind = "any"

    def __init__(
        self,
        channels: int,
        hidden: int = 256,
        dtype: torch.dtype = torch.float32,
    ):
        super().__init__(dtype=dtype)
        self.mlp = _mlp(channels, hidden, dtype)

    def pool(self, features: Tensor) -> Tensor:
        if not isinstance(features, Tensor) or features.ndim not in (3, 4):
            shape = tuple(features.shape) if isinstance(features, Tensor) else type(features).__name__
            raise ValueError(f"GlobalPoolMLPHead: expected (B, C, h, w) or (B, T, D) features, got {shape}")
        with full_precision(features.device):
            features = features.to(self.dtype)
            return features.mean((-2, -1)) if features.ndim == 4 else features.mean(-2)

    def reduce(self, pooled: Tensor) -> Tensor:
        with full_precision(pooled.device):
            return self.mlp(pooled)

    def decode(self, reduced: Tensor) -> PoseOutput:
        return split_pose_vector(reduced)
