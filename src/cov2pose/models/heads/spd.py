"""SPD heads: a covariance of the features -> SPDNet (BiMap + ReEig) -> Cholesky pose decoder.

``SPDPoseHead`` is the paper's head ("spd": spatial covariance over the h * w positions) and, with another
``covariance`` choice, ablation B ("channel_spd": C x C channel covariance) and the ViT variant of
supplementary F ("token_spd": T x T token covariance); trained on another loss, ablation C ("log_tangent").
``EulerSPDHead`` is the SPD(3) Euler-angle variant of supplementary C.
"""

from __future__ import annotations

import warnings

import torch
import torch.nn.functional as F
from torch import Tensor

from cov2pose.models.heads.base import OUTPUT_DTYPE, PoseHead, PoseOutput, full_precision, pool_size
from cov2pose.pose import decode_pose, decode_pose_euler, valid_6d
from cov2pose.spd import ReEig, SPDNet, channel_covariance, spatial_covariance, token_covariance

COVARIANCES = {"spatial": spatial_covariance, "channel": channel_covariance, "token": token_covariance}
# Above this size the first BiMap and ReEig get expensive (2304 x 2304 for B6 channels: ~0.2 s per batch of 8
# just to pool, and a 2304 x 512 BiMap); warn so nobody picks it by accident.
HEAVY_COVARIANCE = 1024


class SPDPoseHead(PoseHead):
    """features -> covariance (B, N, N) -> SPDNet(dims) (B, 4, 4) -> decode_pose.

    Args:
        dims: SPD sizes [N, ..., 4]; N is the covariance size (h * w after ``pool_to``, C, or T).
        covariance: "spatial" (paper), "channel" (ablation B) or "token" (ViT tokens).
        pool_to: (h, w) for an adaptive average pooling of the feature map before a spatial covariance
            (supplementary E: keeps N moderate), or None.
        eps: ReEig threshold (1e-4 in the paper).
        rectify: False leaves ReEig out (a plain BiMap stack: the no-ReEig control of the ablation study).
        dtype: float32 or float64 for the covariance, the BiMap weights and the decode.
        cov_normalize: None, or "trace" to divide each covariance by tr / N (mean eigenvalue 1); see
            benchmarks/bench_head_precision.py for when that matters.
    """

    def __init__(
        self,
        dims: list[int],
        covariance: str = "spatial",
        pool_to: tuple[int, int] | None = None,
        eps: float = 1e-4,
        dtype: torch.dtype = torch.float32,
        cov_normalize: str | None = None,
        rectify: bool = True,
    ):
        super().__init__(dtype=dtype)
        if covariance not in COVARIANCES:
            raise ValueError(f"covariance must be one of {sorted(COVARIANCES)}, got {covariance!r}")
        if cov_normalize not in (None, "trace"):
            raise ValueError(f"cov_normalize must be null or 'trace', got {cov_normalize!r}")
        if pool_to is not None and covariance == "token":
            raise ValueError("pool_to applies to CNN feature maps, not to ViT tokens")
        self.covariance = covariance
        self.input_kind = "tokens" if covariance == "token" else "map"
        self.pool_to = pool_size(pool_to)
        self.cov_normalize = cov_normalize
        if dims[0] > HEAVY_COVARIANCE:
            warnings.warn(
                f"SPD head on a {dims[0]} x {dims[0]} {covariance} covariance: the first BiMap/ReEig "
                "layers are heavy (seconds per batch on a CPU); consider a smaller N",
                stacklevel=2,
            )
        self.spdnet = SPDNet(dims, eps=eps, rectify=rectify, dtype=dtype)

    @property
    def dims(self) -> list[int]:
        return self.spdnet.dims

    @property
    def reeig_layers(self) -> list[ReEig]:
        return [reeig for _, reeig in self.spdnet.blocks() if reeig is not None]

    def pool(self, features: Tensor) -> Tensor:
        """(B, C, h, w) or (B, T, D) -> (B, N, N) covariance in the head's dtype."""
        self._check_input(features)
        with full_precision(features.device):
            features = features.to(self.dtype)
            if self.pool_to is not None:
                features = F.adaptive_avg_pool2d(features, self.pool_to)
            cov = COVARIANCES[self.covariance](features)
            if self.cov_normalize == "trace":
                n = cov.shape[-1]
                trace = torch.diagonal(cov, dim1=-2, dim2=-1).sum(-1)
                cov = cov * (n / trace.clamp_min(torch.finfo(cov.dtype).tiny))[..., None, None]
        return cov

    def reduce(self, pooled: Tensor) -> Tensor:
        """(B, N, N) -> (B, n, n) SPD through the BiMap + ReEig layers."""
        with full_precision(pooled.device):
            return self.spdnet(pooled.to(self.dtype))

    def decode(self, reduced: Tensor) -> PoseOutput:
        """(B, 4, 4) SPD -> R, normalised t, u, v (float32) by the Cholesky codec; "spd" is the input."""
        with full_precision(reduced.device):
            R, t, u, v = decode_pose(reduced)
            valid = valid_6d(u, v)  # in the head's dtype, where the decode ran
        return {
            "R": R.to(OUTPUT_DTYPE),
            "t": t.to(OUTPUT_DTYPE),
            "u": u.to(OUTPUT_DTYPE),
            "v": v.to(OUTPUT_DTYPE),
            "spd": reduced,
            "valid": valid,
        }

    def extra_repr(self) -> str:
        pool = f", pool_to={self.pool_to}" if self.pool_to else ""
        norm = f", cov_normalize={self.cov_normalize!r}" if self.cov_normalize else ""
        return f"covariance={self.covariance!r}{pool}, dtype={self.dtype}{norm}"


class EulerSPDHead(SPDPoseHead):
    """Supplementary C: SPDNet down to 3 x 3, decoded as Euler angles + t (``decode_pose_euler``).

    Trained by geodesic(R, R_gt) + |t - t_gt| (``LOSSES["pose_without_6d"]``: eq. 10 without the 6D
    regulariser, which has nothing to act on).
    """

    def decode(self, reduced: Tensor) -> PoseOutput:
        with full_precision(reduced.device):
            R, t, _angles = decode_pose_euler(reduced)
        valid = torch.ones(R.shape[:-2], dtype=torch.bool, device=R.device)  # Euler angles never degenerate
        return {
            "R": R.to(OUTPUT_DTYPE),
            "t": t.to(OUTPUT_DTYPE),
            "u": None,
            "v": None,
            "spd": reduced,
            "valid": valid,
        }
