"""Pose heads by name: ``build_head(name, feature_shape, ...)``.

========== ============================================================== ===================
name       what                                                           paper
========== ============================================================== ===================
spd        spatial covariance (N = h w) -> SPDNet -> SPD(4) Cholesky       the method (4.1-4.3)
channel_spd channel covariance (C x C) -> SPDNet -> SPD(4) Cholesky         ablation B
mlp        upper triangle of the spatial covariance -> 256 -> 9            ablation A
log_tangent spd head trained with the Log-Euclidean Frobenius loss          ablation C
euler_spd  spatial covariance -> SPDNet -> SPD(3) Euler codec              supplementary C
gap_mlp    global average pool -> 256 -> 9 (first-order baseline)          5.6 / supp. F
token_spd  ViT patch-token covariance (T x T) -> SPDNet -> SPD(4)          supplementary F
========== ============================================================== ===================
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from cov2pose._typed_config import check_ints
from cov2pose.models.heads.base import PoseHead, PoseOutput, auto_spd_dims, check_spd_dims, pool_size
from cov2pose.models.heads.euclidean import CovarianceMLPHead, GlobalPoolMLPHead
from cov2pose.models.heads.spd import EulerSPDHead, SPDPoseHead

# name -> (class, covariance, SPD output size, features it needs)
_SPD_HEADS = {
    "spd": (SPDPoseHead, "spatial", 4, "map"),
    "channel_spd": (SPDPoseHead, "channel", 4, "map"),
    "log_tangent": (SPDPoseHead, "spatial", 4, "map"),
    "euler_spd": (EulerSPDHead, "spatial", 3, "map"),
    "token_spd": (SPDPoseHead, "token", 4, "tokens"),
}
HEAD_NAMES = (*_SPD_HEADS, "mlp", "gap_mlp")
# heads trained on a loss of their own under loss.kind=pose: ablation C on the log-tangent space, the Euler
# head without the 6D regulariser (it has no 6D output); keys of cov2pose.pose.LOSSES
OWN_LOSSES = {"log_tangent": "log_tangent", "euler_spd": "pose_without_6d"}

__all__ = [
    "HEAD_NAMES",
    "OWN_LOSSES",
    "CovarianceMLPHead",
    "EulerSPDHead",
    "GlobalPoolMLPHead",
    "PoseHead",
    "PoseOutput",
    "SPDPoseHead",
    "auto_spd_dims",
    "build_head",
    "covariance_size",
    "head_loss",
]


def covariance_size(name: str, feature_shape: tuple[int, ...], pool_to=None) -> int:
    """N, the side of the matrix that head ``name`` pools from features of ``feature_shape`` (one image)."""
    if name in ("spd", "log_tangent", "euler_spd", "mlp"):
        h, w = pool_to if pool_to is not None else feature_shape[1:]
        return int(h) * int(w)
    if name == "channel_spd":
        return int(feature_shape[0])
    if name == "token_spd":
        return int(feature_shape[0])
    raise ValueError(f"head {name!r} pools no covariance")


def head_loss(kind: str, head: str) -> str:
    """The ``cov2pose.pose.LOSSES`` key that trains ``head`` under the config's ``loss.kind``."""
    return OWN_LOSSES.get(head, kind) if kind == "pose" else kind


def build_head(
    name: str,
    feature_shape: tuple[int, ...],
    *,
    spd_dims: Sequence[int] | None = None,
    pool_to: tuple[int, int] | None = None,
    reeig_eps: float = 1e-4,
    reeig: bool = True,
    dtype: torch.dtype = torch.float32,
    cov_normalize: str | None = None,
    mlp_hidden: int = 256,
) -> PoseHead:
    """Build head ``name`` for backbone features of ``feature_shape``: (C, h, w) for a CNN map, (T, D) for
    ViT tokens. ``spd_dims=None`` picks sizes with :func:`auto_spd_dims`; ``reeig=False`` builds the SPD heads
    without ReEig. Checks what depends on the
    features (N, map or tokens); :class:`ModelConfig` checks the rest.
    """
    if name not in HEAD_NAMES:
        raise ValueError(f"unknown head {name!r}; choose one of: {', '.join(HEAD_NAMES)}")
    kind = "map" if len(feature_shape) == 3 else "tokens"
    if name == "gap_mlp":
        channels = feature_shape[0] if kind == "map" else feature_shape[-1]
        return GlobalPoolMLPHead(channels, hidden=mlp_hidden, dtype=dtype)
    pool_to = _check_fits_features(name, kind, pool_to)
    n = covariance_size(name, feature_shape, pool_to)
    if name == "mlp":
        return CovarianceMLPHead(n, hidden=mlp_hidden, pool_to=pool_to, dtype=dtype)
    cls, covariance, out_dim, _ = _SPD_HEADS[name]
    what = {
        "spatial": "h * w of the feature map" + (" after pool_to" if pool_to else ""),
        "channel": "channels C",
        "token": "number of patch tokens T",
    }[covariance]
    if n < out_dim:
        raise ValueError(
            f"head {name!r}: a {n} x {n} covariance ({what}) is smaller than the {out_dim} x "
            f"{out_dim} SPD output; use a larger input or pool_to"
        )
    dims = auto_spd_dims(n, out_dim) if spd_dims is None else check_spd_dims(spd_dims, n, out_dim, name, what)
    return cls(
        dims,
        covariance=covariance,
        pool_to=pool_to,
        eps=reeig_eps,
        dtype=dtype,
        cov_normalize=cov_normalize,
        rectify=reeig,
    )


def _check_fits_features(name: str, kind: str, pool_to) -> tuple[int, int] | None:
    """ValueError unless head ``name`` takes the backbone's ``kind`` of features ("map" or "tokens") and
    ``pool_to`` (None or (h, w)) applies to it; returns ``pool_to`` as a tuple."""
    needs = _SPD_HEADS[name][3] if name in _SPD_HEADS else "map"
    if needs != kind:
        got = "ViT tokens (B, T, D)" if kind == "tokens" else "a CNN feature map (B, C, h, w)"
        fix = "use head 'token_spd' (or 'gap_mlp')" if kind == "tokens" else "use a ViT backbone"
        raise ValueError(
            f"head {name!r} needs {'tokens' if needs == 'tokens' else 'a feature map'}, "
            f"but the backbone gives {got}: {fix}"
        )
    if pool_to is None:
        return None
    if kind != "map" or name == "channel_spd":
        raise ValueError(f"pool_to (spatial downsampling) does not apply to head {name!r}; use null")
    return pool_size(check_ints("pool_to", pool_to, 2, what="[h, w], positive integers, or null"))
