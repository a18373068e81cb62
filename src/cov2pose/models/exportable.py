"""The trained network as one traceable graph, for ``torch.export``: camera image in, pose out.

``Cov2Pose.forward`` validates as it goes (symmetry, finiteness, positive definiteness raise ValueError) and
ReEig skips its eigendecomposition when a Cholesky test shows nothing to lift; both are data-dependent Python
branches, and BiMap and ReEig are custom autograd Functions. :class:`ExportablePoseNetwork` computes the same
function with plain tensor operations only, so that ``torch.export`` gives a graph of standard ATen ops that a
Python with nothing but torch loads:

* BiMap: W^T (X W), symmetrised, the same products as the module;
* ReEig: Y = X + U diag(max(eps - lambda, 0)) U^T, one ``linalg.eigh`` per layer. Where every eigenvalue
  exceeds eps the added term is exactly zero and Y = X, what the eager Cholesky shortcut returns; elsewhere
  it is the eager function's lift (which skips the zero columns);
* decode: ``linalg.cholesky_ex`` of the symmetric part, then the eq. 9 reading of the factor; instead of
  raising, a matrix that is not positive definite gives ``valid`` False (as a degenerate 6D output does).

Input: uint8 RGB images (B, H, W, 3) at ``image_size`` (the training camera's); the graph resizes them to
the network's input size and normalises them exactly as ``cov2pose predict`` does. Output: R (B, 3, 3),
t (B, 3) float32 in the training data's unit (millimetres for BOP data), valid (B,) bool.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cov2pose.models.heads import EulerSPDHead, SPDPoseHead
from cov2pose.models.network import Cov2Pose
from cov2pose.pose import factor_to_pose_unchecked, valid_6d
from cov2pose.spd import SPDNet

__all__ = ["ExportablePoseNetwork", "rectify_eigenvalues", "spdnet_traceable"]


def rectify_eigenvalues(x: Tensor, eps: float) -> Tensor:
    """ReEig without branches: (..., n, n) symmetric -> X + U diag(max(eps - lambda, 0)) U^T (..., n, n)."""
    eigenvalues, eigenvectors = torch.linalg.eigh(x)
    lift = (eps - eigenvalues).clamp_min(0)
    return x + (eigenvectors * lift.unsqueeze(-2)) @ eigenvectors.mT


def spdnet_traceable(spdnet: SPDNet, x: Tensor) -> Tensor:
    """An ``SPDNet``'s forward (BiMap + ReEig blocks) without checks: (..., n, n) -> (..., m, m)."""
    for bimap, reeig in spdnet.blocks():
        y = bimap.weight.mT @ (x @ bimap.weight)
        x = 0.5 * (y + y.mT)
        if reeig is not None:
            x = rectify_eigenvalues(x, float(reeig.eps))
    return x


def _decode_traceable(spd: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """(B, 4, 4) SPD -> R (B, 3, 3), normalised t (B, 3), valid (B,): the Cholesky codec without raising."""
    L, info = torch.linalg.cholesky_ex(0.5 * (spd + spd.mT))
    R, t, u, v = factor_to_pose_unchecked(L)
    finite = torch.isfinite(t).all(-1) & torch.isfinite(R).flatten(-2).all(-1)
    return R, t, valid_6d(u, v) & (info == 0) & finite


class ExportablePoseNetwork(nn.Module):
    """uint8 images (B, H, W, 3) -> (R (B, 3, 3), t (B, 3) in the data's unit, valid (B,)), traceable.

    Args:
        model: a trained :class:`Cov2Pose` (its modules are shared, not copied).
        t_min, t_range: the checkpoint's TranslationNormalizer (t = t_norm * t_range + t_min, per axis).
        image_size: (H, W) of the images the graph takes; None: the network's input size (no resize).
    """

    mean: Tensor  # buffers: (3, 1, 1) ImageNet statistics, (3,) normaliser of t
    std: Tensor
    t_min: Tensor
    t_range: Tensor

    def __init__(
        self,
        model: Cov2Pose,
        t_min: Sequence[float],
        t_range: Sequence[float],
        image_size: Sequence[int] | None = None,
    ):
        super().__init__()
        if isinstance(model.head, EulerSPDHead):
            raise ValueError("export: the Euler-angle head (supplementary C) has no traceable decode")
        self.model = model
        self.input_size = tuple(int(s) for s in model.input_size)
        self.image_size = tuple(int(s) for s in image_size) if image_size else self.input_size
        mean, std = model.backbone.mean, model.backbone.std
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(3, 1, 1))
        self.register_buffer("t_min", torch.tensor(t_min, dtype=torch.float64))
        self.register_buffer("t_range", torch.tensor(t_range, dtype=torch.float64))

    def preprocess(self, images: Tensor) -> Tensor:
        """uint8 (B, H, W, 3) -> the normalised float32 (B, 3, h, w) input (``cov2pose.data.transforms``)."""
        x = images.permute(0, 3, 1, 2).float() / 255.0
        if self.image_size != self.input_size:
            x = F.interpolate(x, size=self.input_size, mode="bilinear", align_corners=False, antialias=True)
        return (x - self.mean) / self.std

    def network(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Normalised (B, 3, h, w) -> R (B, 3, 3), normalised t (B, 3), valid (B,)."""
        head = self.model.head
        pooled = head.pool(self.model.backbone(x))
        if isinstance(head, SPDPoseHead):
            R, t, valid = _decode_traceable(spdnet_traceable(head.spdnet, pooled))
            return R.float(), t.float(), valid
        out = head.decode(head.reduce(pooled))  # the Euclidean heads have no data-dependent branch
        return out["R"], out["t"], out["valid"]

    def forward(self, images: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        R, t_norm, valid = self.network(self.preprocess(images))
        t = (t_norm.double() * self.t_range + self.t_min).float()
        return R, t, valid
