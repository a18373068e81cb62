"""Training losses: the pose loss of eq. 10 (optionally up to symmetries), the point loss of the symmetry
pilot and the log-tangent loss of ablation C (supplementary B)."""

from __future__ import annotations

from collections.abc import Callable

import torch

from cov2pose.spd import logeig

from ._checks import check_trailing_shape
from .rotation import geodesic_distance


def orthonormality_regularizer(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """<u, v>^2 + (|u| - 1)^2 + (|v| - 1)^2 per batch element, (..., 3) x2 -> (...).

    Zero iff u and v are orthonormal.
    """
    check_trailing_shape(u, (3,), "u")
    check_trailing_shape(v, (3,), "v")
    inner = (u * v).sum(-1)
    norm_u = torch.linalg.vector_norm(u, dim=-1)
    norm_v = torch.linalg.vector_norm(v, dim=-1)
    return inner**2 + (norm_u - 1) ** 2 + (norm_v - 1) ** 2


def translation_error(t: torch.Tensor, t_gt: torch.Tensor) -> torch.Tensor:
    """Euclidean norm |t - t_gt|, (..., 3) x2 -> (...). Its gradient at zero error is the subgradient 0."""
    check_trailing_shape(t, (3,), "t")
    check_trailing_shape(t_gt, (3,), "t_gt")
    return torch.linalg.vector_norm(t - t_gt, dim=-1)


def pose_loss(
    R: torch.Tensor,
    t: torch.Tensor,
    u: torch.Tensor,
    v: torch.Tensor,
    R_gt: torch.Tensor,
    t_gt: torch.Tensor,
    weight: float = 1e-3,
    rotation_error: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] = geodesic_distance,
) -> dict[str, torch.Tensor]:
    """Eq. 10: geodesic(R, R_gt) + |t - t_gt|_2 + weight * (<u,v>^2 + (|u|-1)^2 + (|v|-1)^2).

    Args:
        R: (..., 3, 3) predicted rotation (from :func:`decode_pose`).
        t: (..., 3) predicted (normalised) translation.
        u, v: (..., 3) raw predicted 6D vectors (before Gram-Schmidt).
        R_gt: (..., 3, 3) ground-truth rotation.
        t_gt: (..., 3) ground-truth translation, normalised like ``t``.
        weight: the regulariser factor lambda (1e-3 in the paper).
        rotation_error: (R, R_gt) -> (...) radians; e.g. a symmetry-aware distance (the pilot's
            :func:`~cov2pose.pose.symmetric_geodesic_distance`) instead of the geodesic distance.

    Returns:
        dict of scalar tensors, each a mean over all batch elements: ``"rotation"`` (radians),
        ``"translation"``, ``"regularizer"`` (unweighted) and ``"loss"`` = rotation + translation
        + weight * regularizer.
    """
    rotation = rotation_error(R, R_gt).mean()
    translation = translation_error(t, t_gt).mean()
    regularizer = orthonormality_regularizer(u, v).mean()
    return {
        "loss": rotation + translation + weight * regularizer,
        "rotation": rotation,
        "translation": translation,
        "regularizer": regularizer,
    }


def point_pose_loss(
    R: torch.Tensor,
    t: torch.Tensor,
    u: torch.Tensor,
    v: torch.Tensor,
    R_gt: torch.Tensor,
    t_gt: torch.Tensor,
    points: torch.Tensor,
    symmetric: bool,
    scale: float,
    weight: float = 1e-3,
) -> dict[str, torch.Tensor]:
    """The symmetry pilot's point loss: ADD (or ADD-S, nearest points, if ``symmetric``) / ``scale`` +
    weight * the 6D regulariser, batch means. t, t_gt and points in one unit (mm); ``scale`` (the object's
    diameter) makes the loss unitless, comparable with eq. 10's. Returns "loss", "points", "regularizer".
    """
    from .symmetry import add_distances

    distance = add_distances(R, t, R_gt, t_gt, points, symmetric).mean() / scale
    regularizer = orthonormality_regularizer(u, v).mean()
    return {"loss": distance + weight * regularizer, "points": distance, "regularizer": regularizer}


def log_tangent_loss(Z: torch.Tensor, Z_gt: torch.Tensor) -> torch.Tensor:
    """Ablation C: |LogEig(Z) - LogEig(Z_gt)|_F^2, mean over the batch.

    Args:
        Z: (..., n, n) predicted SPD matrix (the SPD head's output, no Cholesky decoder).
        Z_gt: (..., n, n) SPD pose label, e.g. ``encode_pose(R_gt, t_gt)``.

    Returns:
        scalar tensor.
    """
    if Z.ndim < 2 or Z.shape[-1] != Z.shape[-2]:
        raise ValueError(f"Z: expected square SPD matrices (..., n, n), got {tuple(Z.shape)}")
    if Z_gt.shape[-2:] != Z.shape[-2:]:
        raise ValueError(f"Z_gt: expected shape (..., {Z.shape[-2]}, {Z.shape[-1]}), got {tuple(Z_gt.shape)}")
    diff = logeig(Z) - logeig(Z_gt)
    return (diff * diff).sum((-2, -1)).mean()
