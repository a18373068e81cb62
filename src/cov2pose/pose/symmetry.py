"""Point-based pose errors and the losses of the symmetry pilot study (supplementary, "Pilot study on
symmetry handling").

:func:`add_distances` is the differentiable ADD / ADD-S (validation computes ADD(-S) with it; its batch
mean is the pilot's point-matching loss); :func:`symmetric_geodesic_distance` is the pilot's symmetry-aware
rotation error. Both need information Cov2Pose does not otherwise use (model points, symmetry annotations),
so neither is in the default training loss (``cov2pose.pose.LOSSES``: "points", "symmetric").
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

from ._checks import check_trailing_shape
from .rotation import geodesic_distance


def transform_points(R: torch.Tensor, t: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """x' = R x + t for (..., P, 3) points under (..., 3, 3), (..., 3) poses -> (..., P, 3)."""
    check_trailing_shape(R, (3, 3), "R")
    check_trailing_shape(t, (3,), "t")
    check_trailing_shape(points, (3,), "points")
    if points.ndim < 2:
        raise ValueError(f"points: expected shape (..., P, 3), got {tuple(points.shape)}")
    return points @ R.transpose(-1, -2) + t[..., None, :]


def add_distances(
    R: torch.Tensor,
    t: torch.Tensor,
    R_gt: torch.Tensor,
    t_gt: torch.Tensor,
    points: torch.Tensor,
    symmetric: bool = False,
) -> torch.Tensor:
    """ADD (or ADD-S if ``symmetric``) of each pose, differentiable: (...) mean point distances.

    ``symmetric=False``: mean distance between corresponding transformed points (ADD).
    ``symmetric=True``: for each ground-truth-transformed point the distance to the NEAREST predicted point
    (ADD-S, bop_toolkit's ``adi``), so any pose that maps the point set onto itself scores 0.
    ``cov2pose.metrics`` computes the same errors in numpy for evaluation.

    Args:
        R, t: (..., 3, 3), (..., 3) predicted pose.
        R_gt, t_gt: (..., 3, 3), (..., 3) ground-truth pose.
        points: (P, 3) model points shared by the batch, or (..., P, 3) per batch element.

    Returns:
        (...) distances in the units of ``points`` / ``t``.
    """
    pred = transform_points(R, t, points)
    gt = transform_points(R_gt, t_gt, points)
    if symmetric:
        pred, gt = torch.broadcast_tensors(pred, gt)
        dist = torch.cdist(gt, pred).min(dim=-1).values
    else:
        dist = torch.linalg.vector_norm(pred - gt, dim=-1)
    return dist.mean(dim=-1)


def symmetry_tensors(
    symmetries: Mapping | None, dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """An object's symmetries as JSON types (``{"discrete": [3 x 3 lists], "axis": [x, y, z] or None}``, as
    checkpoints and ``cov2pose.data.bop_objects.symmetry_rotations`` store them; None: no symmetry) ->
    (discrete (K, 3, 3), K >= 0; axis (3,) or None), the arguments of :func:`symmetric_geodesic_distance`."""
    symmetries = symmetries or {}
    discrete = torch.as_tensor(symmetries.get("discrete") or [], dtype=dtype).reshape(-1, 3, 3)
    axis = symmetries.get("axis")
    return discrete, None if axis is None else torch.as_tensor(axis, dtype=dtype)


def symmetric_geodesic_distance(
    R: torch.Tensor,
    R_gt: torch.Tensor,
    symmetries: torch.Tensor | None = None,
    axis: torch.Tensor | None = None,
) -> torch.Tensor:
    """Rotation error up to the object's symmetries: min over symmetries S of the angle of R^T R_gt S.

    Args:
        R, R_gt: (..., 3, 3) predicted and ground-truth rotations.
        symmetries: (K, 3, 3) discrete symmetry rotations of the object (model frame), or None; the identity
            is always a candidate.
        axis: (3,) unit axis of a continuous symmetry (model frame), or None. Rotations about it cost nothing:
            the error is then the angle between R S a and R_gt a (the twist about a is free, the swing is
            what remains), min over the discrete S.

    Returns:
        (...) radians in [0, pi]; equal to :func:`geodesic_distance` without symmetries.
    """
    check_trailing_shape(R, (3, 3), "R")
    check_trailing_shape(R_gt, (3, 3), "R_gt")
    eye = torch.eye(3, dtype=R.dtype, device=R.device)[None]
    if symmetries is not None:
        check_trailing_shape(symmetries, (3, 3), "symmetries")
        if symmetries.ndim != 3:
            raise ValueError(f"symmetries: expected shape (K, 3, 3), got {tuple(symmetries.shape)}")
        eye = torch.cat((eye, symmetries.to(R)), dim=0)
    candidates = R_gt[..., None, :, :] @ eye  # (..., K+1, 3, 3)
    if axis is None:
        return geodesic_distance(R[..., None, :, :], candidates).min(dim=-1).values
    check_trailing_shape(axis, (3,), "axis")
    a = axis.to(R) / torch.linalg.vector_norm(axis)
    predicted = (R @ a)[..., None, :]  # (..., 1, 3)
    target = candidates @ a  # (..., K+1, 3)
    # atan2(|p x q|, p . q): accurate and with a bounded gradient at 0, as geodesic_distance
    cross = torch.linalg.vector_norm(torch.linalg.cross(predicted.expand_as(target), target), dim=-1)
    return torch.atan2(cross, (predicted * target).sum(-1)).min(dim=-1).values
