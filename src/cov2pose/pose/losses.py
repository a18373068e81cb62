"""Training losses: the pose loss of eq. 10 (optionally up to symmetries), the point loss of the symmetry
pilot and the log-tangent loss of ablation C (supplementary B), and :data:`LOSSES`, the one registry the
trainer picks from: ``LOSSES[kind](prediction, target, options) -> {"loss": total, other logged parts}``.

Adding a loss: a function of that signature, one entry in :data:`LOSSES`, and its name in the config's
``loss.kind`` choices.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial

import torch

from cov2pose.spd import logeig

from ._checks import check_trailing_shape
from .cholesky_codec import encode_pose
from .normalize import TranslationNormalizer
from .rotation import geodesic_distance
from .symmetry import add_distances, symmetric_geodesic_distance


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
    translation_weight: float = 1.0,
) -> dict[str, torch.Tensor]:
    """Eq. 10: geodesic(R, R_gt) + |t - t_gt|_2 + weight * (<u,v>^2 + (|u|-1)^2 + (|v|-1)^2), the translation
    term optionally scaled by ``translation_weight`` (1 in the paper).

    Args:
        R: (..., 3, 3) predicted rotation (from :func:`decode_pose`).
        t: (..., 3) predicted (normalised) translation.
        u, v: (..., 3) raw predicted 6D vectors (before Gram-Schmidt).
        R_gt: (..., 3, 3) ground-truth rotation.
        t_gt: (..., 3) ground-truth translation, normalised like ``t``.
        weight: the regulariser factor lambda (1e-3 in the paper).
        rotation_error: (R, R_gt) -> (...) radians; e.g. a symmetry-aware distance (the pilot's
            :func:`~cov2pose.pose.symmetric_geodesic_distance`) instead of the geodesic distance.
        translation_weight: the factor of the translation term: the geodesic is in radians, the translation
            in the normaliser's unit (the training range), so 1 sets an exchange rate between the two.

    Returns:
        dict of scalar tensors, each a mean over all batch elements: ``"rotation"`` (radians),
        ``"translation"``, ``"regularizer"`` (both unweighted) and ``"loss"`` = rotation
        + translation_weight * translation + weight * regularizer.
    """
    rotation = rotation_error(R, R_gt).mean()
    translation = translation_error(t, t_gt).mean()
    regularizer = orthonormality_regularizer(u, v).mean()
    return {
        "loss": rotation + translation_weight * translation + weight * regularizer,
        "rotation": rotation,
        "translation": translation,
        "regularizer": regularizer,
    }


def point_pose_loss(
    prediction: Mapping[str, torch.Tensor | None],
    target: Mapping[str, torch.Tensor],
    points: torch.Tensor,
    symmetric: bool,
    scale: float,
    weight: float = 1e-3,
) -> dict[str, torch.Tensor]:
    """The symmetry pilot's point loss: ADD (or ADD-S, nearest points, if ``symmetric``) / ``scale`` +
    weight * the 6D regulariser, batch means.

    ``prediction``: "R" (..., 3, 3), "t" (..., 3), the raw 6D "u", "v" (..., 3); ``target``: "R", "t";
    both translations and ``points`` (P, 3) in one unit (mm); ``scale`` (the object's diameter) makes the
    loss unitless, comparable with eq. 10's. Returns "loss", "points", "regularizer".
    """
    R, t, u, v = (_present(prediction, key) for key in ("R", "t", "u", "v"))
    distance = add_distances(R, t, target["R"], target["t"], points, symmetric).mean() / scale
    regularizer = orthonormality_regularizer(u, v).mean()
    return {"loss": distance + weight * regularizer, "points": distance, "regularizer": regularizer}


def _present(prediction: Mapping[str, torch.Tensor | None], key: str) -> torch.Tensor:
    value = prediction.get(key)
    if value is None:
        raise ValueError(
            f"point_pose_loss: the prediction has no {key!r} (a 6D-rotation head predicts R, t, u, v)"
        )
    return value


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


@dataclass(frozen=True)
class LossOptions:
    """What a loss needs besides the prediction and the target.

    Args:
        normalizer: the training split's :class:`TranslationNormalizer`; the network predicts normalised t.
        weight: lambda of eq. 10, the factor of the 6D orthonormality regulariser (1e-3 in the paper).
        translation_weight: the factor of eq. 10's translation term (1 in the paper; "pose", "symmetric").
        symmetry_rotations: (K, 3, 3) discrete symmetries of the object, K >= 0 ("symmetric").
        symmetry_axis: (3,) axis of a continuous symmetry, or None ("symmetric").
        points: (P, 3) model points in t's unit ("points").
        diameter: the object's diameter in t's unit, the point loss's scale ("points").
        symmetric: ADD-S (nearest points) instead of ADD ("points").
    """

    normalizer: TranslationNormalizer
    weight: float = 1e-3
    translation_weight: float = 1.0
    symmetry_rotations: torch.Tensor | None = None
    symmetry_axis: torch.Tensor | None = None
    points: torch.Tensor | None = None
    diameter: float | None = None
    symmetric: bool = False


# prediction: the head's dict ("R" (B, 3, 3), "t" (B, 3) normalised, "u", "v" (B, 3) or None, "spd");
# target: {"R": (B, 3, 3), "t": (B, 3) in the dataset's unit}.
Loss = Callable[[Mapping[str, torch.Tensor | None], Mapping[str, torch.Tensor], LossOptions], dict]


def _paper(prediction, target, options: LossOptions) -> dict[str, torch.Tensor]:
    """Eq. 10 on the normalised translation."""
    R, t = prediction["R"], prediction["t"]
    R_gt, t_gt = target["R"].to(R.dtype), options.normalizer.normalize(target["t"]).to(t.dtype)
    return pose_loss(
        R,
        t,
        prediction["u"],
        prediction["v"],
        R_gt,
        t_gt,
        options.weight,
        translation_weight=options.translation_weight,
    )


def _symmetric(prediction, target, options: LossOptions) -> dict[str, torch.Tensor]:
    """Eq. 10 with the rotation error taken up to the object's symmetries."""
    R, t = prediction["R"], prediction["t"]
    R_gt, t_gt = target["R"].to(R.dtype), options.normalizer.normalize(target["t"]).to(t.dtype)
    error = partial(
        symmetric_geodesic_distance, symmetries=options.symmetry_rotations, axis=options.symmetry_axis
    )
    return pose_loss(
        R, t, prediction["u"], prediction["v"], R_gt, t_gt, options.weight, error, options.translation_weight
    )


def _points(prediction, target, options: LossOptions) -> dict[str, torch.Tensor]:
    """ADD(-S) over the diameter, on the translation in the dataset's unit."""
    if options.points is None or not options.diameter:
        raise ValueError("loss.kind=points needs the object's model points and diameter")
    t = options.normalizer.denormalize(prediction["t"].float())
    return point_pose_loss(
        {**prediction, "t": t}, target, options.points, options.symmetric, options.diameter, options.weight
    )


def _log_tangent(prediction, target, options: LossOptions) -> dict[str, torch.Tensor]:
    """Ablation C: trained on the SPD output; the decoded pose's errors are logged, not trained on."""
    Z = prediction["spd"]
    R, t = prediction["R"], prediction["t"]
    t_gt = options.normalizer.normalize(target["t"])
    with torch.autocast(device_type=Z.device.type, enabled=False):  # the SPD part in the head's dtype
        loss = log_tangent_loss(Z, encode_pose(target["R"].to(Z.dtype), t_gt.to(Z.dtype)))
    with torch.no_grad():
        rotation = geodesic_distance(R, target["R"].to(R.dtype)).mean()
        translation = translation_error(t, t_gt.to(t.dtype)).mean()
    return {"loss": loss.to(R.dtype), "rotation": rotation, "translation": translation}


def _without_6d(prediction, target, options: LossOptions) -> dict[str, torch.Tensor]:
    """Eq. 10 without its regulariser, for a head with no 6D output (the Euler SPD(3) variant)."""
    R, t = prediction["R"], prediction["t"]
    rotation = geodesic_distance(R, target["R"].to(R.dtype)).mean()
    translation = translation_error(t, options.normalizer.normalize(target["t"]).to(t.dtype)).mean()
    loss = rotation + options.translation_weight * translation
    return {"loss": loss, "rotation": rotation, "translation": translation}


LOSSES: dict[str, Loss] = {
    "pose": _paper,  # eq. 10, the paper's
    "symmetric": _symmetric,  # eq. 10 up to the object's symmetries (the symmetry pilot)
    "points": _points,  # ADD(-S) / diameter + lambda * regulariser (the symmetry pilot)
    "log_tangent": _log_tangent,  # ablation C
    "pose_without_6d": _without_6d,  # supplementary C's Euler head
}


def training_loss(kind: str) -> Loss:
    """The registered loss ``kind`` (a :data:`LOSSES` key); ValueError naming the known ones otherwise."""
    if kind not in LOSSES:
        raise ValueError(f"loss kind {kind!r}: expected one of {', '.join(sorted(LOSSES))}")
    return LOSSES[kind]
