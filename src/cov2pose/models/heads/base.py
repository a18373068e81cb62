"""The pose head interface and the rule that picks SPD head sizes.

A head turns backbone features into a pose in three steps, so that the network's forward can spell them out
and the benchmarks can time them one by one:

    pool(features)  -> the descriptor: a covariance (B, N, N), or a pooled vector for the first-order baseline
    reduce(pooled)  -> the compact output: an SPD matrix (B, 4, 4) (or (B, 3, 3)), or a (B, 9) vector
    decode(reduced) -> {"R": (B, 3, 3), "t": (B, 3) normalised, "u", "v": (B, 3) or None,
                        "spd": (B, n, n) or None}

Numerics: everything after the backbone runs with autocast disabled, in ``dtype`` (float32 or float64; the
covariance itself is computed in that dtype from the backbone's features). "R", "t", "u", "v" come back as
float32 so the rest of the pipeline sees one dtype; "spd" stays in the head's dtype.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from contextlib import AbstractContextManager
from typing import TypedDict

import torch
from torch import Tensor, nn

from cov2pose._typed_config import check_ints
from cov2pose.pose import rotation_from_6d, valid_6d
from cov2pose.spd import ReEig

OUTPUT_DTYPE = torch.float32


def auto_spd_dims(n: int, out_dim: int = 4, n_layers: int = 4) -> list[int]:
    """SPD head sizes from ``n`` down to ``out_dim`` with at most ``n_layers`` BiMap layers.

    The paper states the head's input (289 x 289), its output (4 x 4) and its depth (4 BiMap + ReEig
    layers), not the sizes in between; this rule picks them, and the configs use it (``spd_dims: null``).

    Rule: the sizes fall geometrically, d_k = n * (out_dim / n) ** (k / n_layers), each intermediate size
    snapped to the nearest power of two (in log scale); sizes that are not strictly between the previous size
    and ``out_dim`` are dropped, so a small ``n`` gets fewer layers. Examples:
    289 (17 x 17, the paper) -> [289, 128, 32, 16, 4]; 64 (8 x 8) -> [64, 32, 16, 8, 4];
    49 (7 x 7) -> [49, 32, 16, 8, 4]; 625 (25 x 25) -> [625, 128, 64, 16, 4]; 16 -> [16, 8, 4]; 4 -> [4, 4].
    """
    if not isinstance(n, int) or n < out_dim:
        raise ValueError(f"auto_spd_dims: the covariance size n={n!r} must be an integer >= {out_dim}")
    if n_layers < 1:
        raise ValueError(f"auto_spd_dims: n_layers must be >= 1, got {n_layers!r}")
    dims = [n]
    for k in range(1, n_layers):
        geometric = n * (out_dim / n) ** (k / n_layers)
        size = 2 ** round(math.log2(geometric))
        if out_dim < size < dims[-1]:
            dims.append(size)
    dims.append(out_dim)
    return dims


def pool_size(pool_to: Sequence[int] | None) -> tuple[int, int] | None:
    """``pool_to`` (h, w) as a tuple of two ints (a YAML list too), or None: no pooling."""
    if pool_to is None:
        return None
    h, w = pool_to
    return int(h), int(w)


def check_spd_dims(dims, n: int, out_dim: int, head: str, what: str) -> list[int]:
    """Validate user-given SPD head sizes: integers, non-increasing, first == n, last == out_dim."""
    expected = "a list of at least 2 positive integers"
    dims = list(check_ints("spd_dims", dims, what=expected))
    if len(dims) < 2:
        raise ValueError(f"spd_dims={dims!r}: expected {expected}")
    if dims[0] != n:
        raise ValueError(
            f"spd_dims: the first size must equal the covariance size N = {n} ({what}), got {dims!r}; "
            "use spd_dims: null for automatic sizes"
        )
    if dims[-1] != out_dim:
        raise ValueError(f"spd_dims: head {head!r} needs the last size to be {out_dim}, got {dims!r}")
    if any(b > a for a, b in zip(dims, dims[1:], strict=False)):
        raise ValueError(f"spd_dims: sizes must not increase (BiMap only reduces), got {dims!r}")
    return dims


def full_precision(device: torch.device) -> AbstractContextManager:
    """Disable autocast: the SPD part runs in the head's own dtype even under mixed precision."""
    return torch.autocast(device_type=device.type, enabled=False)


class PoseOutput(TypedDict):
    """A head's output: R (B, 3, 3), normalised t (B, 3), the 6D halves u, v (B, 3) (None for the Euler
    head), the reduced SPD matrix (None for the Euclidean heads) and valid (B,) bool."""

    R: Tensor
    t: Tensor
    u: Tensor | None
    v: Tensor | None
    spd: Tensor | None
    valid: Tensor


class PoseHead(nn.Module):
    """Base class of the pose heads; see the module docstring for the pool -> reduce -> decode steps.

    Subclasses set ``input_kind`` ("map": (B, C, h, w) features, "tokens": (B, T, D), "any") and implement
    ``pool``, ``reduce`` and ``decode``. Heads only predict: the loss is ``cov2pose.pose.LOSSES``'s.
    """

    input_kind = "map"

    def __init__(self, dtype: torch.dtype = torch.float32):
        super().__init__()
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"head dtype must be torch.float32 or torch.float64, got {dtype}")
        self.dtype = dtype

    def pool(self, features: Tensor) -> Tensor:
        raise NotImplementedError

    def reduce(self, pooled: Tensor) -> Tensor:
        raise NotImplementedError

    def decode(self, reduced: Tensor) -> PoseOutput:
        raise NotImplementedError

    def forward(self, features: Tensor) -> PoseOutput:
        """features (B, C, h, w) or (B, T, D) -> dict with "R", "t", "u", "v", "spd" and "valid" (B,) bool:
        False where the rotation is the fallback of a degenerate 6D output (``cov2pose.pose.valid_6d``)."""
        return self.decode(self.reduce(self.pool(features)))

    @property
    def reeig_layers(self) -> list[ReEig]:
        """The ReEig modules of the head (empty for the Euclidean heads); each records the fraction of
        eigenvalues it lifted to eps in the last forward pass (``last_lifted_fraction``)."""
        return []

    def _check_input(self, features: Tensor) -> None:
        expected = {"map": 4, "tokens": 3}.get(self.input_kind)
        if not isinstance(features, Tensor) or (expected is not None and features.ndim != expected):
            shape = tuple(features.shape) if isinstance(features, Tensor) else type(features).__name__
            layout = "(B, C, h, w) feature map" if self.input_kind == "map" else "(B, T, D) tokens"
            raise ValueError(f"{type(self).__name__}: expected a {layout}, got {shape}")


def split_pose_vector(y: Tensor) -> PoseOutput:
    """(B, 9) regression output [u (3), v (3), t (3)] -> the head dict (R by Gram-Schmidt, spd None)."""
    y = y.to(OUTPUT_DTYPE)
    u, v, t = y[..., 0:3], y[..., 3:6], y[..., 6:9]
    return {"R": rotation_from_6d(u, v), "t": t, "u": u, "v": v, "spd": None, "valid": valid_6d(u, v)}


def init_pose_regressor(linear: nn.Linear) -> None:
    """Start a (.., 9) regressor at a valid pose: small weights, bias u = e1, v = e2, t = 0.5.

    u = e1, v = e2 keeps Gram-Schmidt away from its collinear singularity at the start; 0.5 is the middle of
    the normalised translation range [0, 1] (supplementary A).
    """
    nn.init.normal_(linear.weight, std=1e-3)
    with torch.no_grad():
        linear.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.5, 0.5, 0.5]))
