"""Rotation representations: 6D (two columns + Gram-Schmidt), unit quaternions, axis-angle, geodesic distance.

Conventions (used throughout cov2pose):
    * rotation matrices act on column vectors, x' = R x; shape (..., 3, 3);
    * the 6D representation is the first two COLUMNS of R, ``u = R[..., :, 0]``, ``v = R[..., :, 1]``;
    * quaternions are scalar-first ``(w, x, y, z)``; shape (..., 4);
    * axis-angle is a rotation vector ``omega = angle * axis``; shape (..., 3).

All functions accept arbitrary leading batch dimensions and are differentiable.
"""

from __future__ import annotations

import torch

from ._checks import check_trailing_shape

# Length below which a vector counts as zero in Gram-Schmidt; keeps the division finite for a collapsed input.
_GS_EPS = 1e-12
# A 6D input is degenerate where |u|, or the part of v orthogonal to u, is at most this many machine epsilons
# times max(1, |v|): there Gram-Schmidt has no direction to normalise (see ``valid_6d``).
_DEGENERATE_ULPS = 100


def _normalize(x: torch.Tensor, eps: float) -> torch.Tensor:
    norm = torch.linalg.vector_norm(x, dim=-1, keepdim=True)
    return x / norm.clamp_min(eps)


def _gram_schmidt(u: torch.Tensor, v: torch.Tensor, eps: float):
    """(b1, b2, u degenerate, v degenerate): the first two columns, fallback included (rotation_from_6d)."""
    u, v = torch.broadcast_tensors(u, v)
    tolerance = _DEGENERATE_ULPS * torch.finfo(u.dtype).eps
    bound = tolerance * torch.linalg.vector_norm(v, dim=-1).clamp_min(1.0)
    u_bad = torch.linalg.vector_norm(u, dim=-1) <= bound
    e1 = torch.zeros_like(u)
    e1[..., 0] = 1.0
    b1 = torch.where(u_bad[..., None], e1, _normalize(u, eps))
    v_perp = v - (b1 * v).sum(-1, keepdim=True) * b1
    v_bad = torch.linalg.vector_norm(v_perp, dim=-1) <= bound
    # fallback second column: the standard basis vector least aligned with b1, made orthogonal to it
    # (|e_k - b1_k b1|^2 = 1 - b1_k^2 >= 2/3, so the normalisation is always well conditioned)
    k = b1.detach().abs().argmin(dim=-1, keepdim=True)
    e_k = torch.zeros_like(b1).scatter_(-1, k, 1.0)
    w = e_k - b1.gather(-1, k) * b1
    b2 = torch.where(v_bad[..., None], _normalize(w, eps), _normalize(v_perp, eps))
    return b1, b2, u_bad, v_bad


def valid_6d(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Where ``rotation_from_6d(u, v)`` is the Gram-Schmidt rotation of (u, v), not its fallback: (...,) bool.

    False where |u| or the part of v orthogonal to u is at most 100 machine epsilons (of the dtype) times
    max(1, |v|): u ~ 0, v ~ 0, or u and v collinear. Prediction code reports such poses (score 0).
    """
    check_trailing_shape(u, (3,), "u")
    check_trailing_shape(v, (3,), "v")
    with torch.no_grad():
        _, _, u_bad, v_bad = _gram_schmidt(u, v, _GS_EPS)
    return ~(u_bad | v_bad)


def rotation_from_6d(u: torch.Tensor, v: torch.Tensor, eps: float = _GS_EPS) -> torch.Tensor:
    """Map a 6D representation to SO(3) by Gram-Schmidt (Zhou et al. 2019); always a rotation.

    b1 = u / |u|, b2 = normalize(v - <b1, v> b1), b3 = b1 x b2, R = [b1 | b2 | b3] (as columns).

    Degenerate input (see :func:`valid_6d`) has no Gram-Schmidt direction; the result is then completed
    deterministically: u ~ 0 gives b1 = e_x; v ~ 0 or v parallel to u gives b2 = the standard basis vector
    least aligned with b1 (the first on ties), made orthogonal to b1. So u = v = 0 gives the identity. The
    fallback is a rotation with finite (zero) gradients, not an estimate: flag it with :func:`valid_6d`.

    Args:
        u: (..., 3) first column direction.
        v: (..., 3) second column direction (need not be orthogonal to u nor unit length).
        eps: lower bound on the norms divided by, so gradients stay finite near the degenerate set.

    Returns:
        (..., 3, 3) rotation matrix (orthonormal, det +1).
    """
    check_trailing_shape(u, (3,), "u")
    check_trailing_shape(v, (3,), "v")
    b1, b2, _, _ = _gram_schmidt(u, v, eps)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)


def rotation_to_6d(R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Return the first two columns ``(u, v)`` of ``R`` (..., 3, 3), each (..., 3)."""
    check_trailing_shape(R, (3, 3), "R")
    return R[..., :, 0], R[..., :, 1]


def skew(w: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) cross-product matrix ``[w]_x`` with ``[w]_x y = w x y``."""
    check_trailing_shape(w, (3,), "w")
    zero = torch.zeros_like(w[..., 0])
    x, y, z = w.unbind(-1)
    return torch.stack(
        (
            torch.stack((zero, -z, y), -1),
            torch.stack((z, zero, -x), -1),
            torch.stack((-y, x, zero), -1),
        ),
        dim=-2,
    )


def rotation_from_axis_angle(rotvec: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: (..., 3) rotation vector -> (..., 3, 3) rotation matrix.

    Uses series expansions of sin(a)/a and (1 - cos a)/a^2 for small angles so the map and its gradient
    are finite at the zero vector.
    """
    check_trailing_shape(rotvec, (3,), "rotvec")
    theta2 = (rotvec * rotvec).sum(-1)
    small = theta2 < 1e-8
    # Double-where: the large-angle branch never sees theta = 0, so its gradient cannot be NaN there.
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    a = torch.where(small, 1 - theta2 / 6 + theta2**2 / 120, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24 + theta2**2 / 720, (1 - torch.cos(theta)) / theta2_safe)
    K = skew(rotvec)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand(K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def rotation_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrix -> (..., 3) rotation vector with angle in [0, pi].

    Goes through the quaternion, which is well conditioned at every angle (including pi).
    """
    q = rotation_to_quaternion(R)
    w = q[..., 0]
    xyz = q[..., 1:]
    sin_half = torch.linalg.vector_norm(xyz, dim=-1)
    angle = 2 * torch.atan2(sin_half, w)  # w >= 0 by construction, so angle in [0, pi]
    small = sin_half < 1e-8
    # angle / sin(angle/2) -> 2 as the angle -> 0
    scale = torch.where(small, torch.full_like(angle, 2.0), angle / sin_half.clamp_min(1e-30))
    return xyz * scale[..., None]


def quaternion_to_rotation(q: torch.Tensor) -> torch.Tensor:
    """Scalar-first quaternion (w, x, y, z), (..., 4) -> (..., 3, 3). The input is normalised first."""
    check_trailing_shape(q, (4,), "q")
    norm = torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    if bool((norm == 0).any()):
        raise ValueError("q: zero quaternion has no rotation; expected non-zero (..., 4) (w, x, y, z)")
    w, x, y, z = (q / norm).unbind(-1)
    return torch.stack(
        (
            torch.stack((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)), -1),
            torch.stack((2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)), -1),
            torch.stack((2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)), -1),
        ),
        dim=-2,
    )


def rotation_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrix -> unit scalar-first quaternion (..., 4) with w >= 0.

    Shepperd's method: of the four algebraically equivalent formulas, each dividing by one of
    4w^2, 4x^2, 4y^2, 4z^2, use the one whose divisor is largest (at least 1/4 of the sum), so there is
    no catastrophic cancellation at any angle, including 180 degrees where w -> 0.
    """
    check_trailing_shape(R, (3, 3), "R")
    m = R
    r00, r11, r22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # 4 * (w^2, x^2, y^2, z^2), each up to the common factor
    diag4 = torch.stack(
        (
            1 + r00 + r11 + r22,
            1 + r00 - r11 - r22,
            1 - r00 + r11 - r22,
            1 - r00 - r11 + r22,
        ),
        dim=-1,
    )
    # Each row: the (unnormalised) quaternion 4*q_i*q computed by dividing by q_i (i = w, x, y, z).
    s21, s02, s10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    a10, a02, a21 = m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] + m[..., 1, 2]
    candidates = torch.stack(
        (
            torch.stack((diag4[..., 0], s21, s02, s10), -1),
            torch.stack((s21, diag4[..., 1], a10, a02), -1),
            torch.stack((s02, a10, diag4[..., 2], a21), -1),
            torch.stack((s10, a02, a21, diag4[..., 3]), -1),
        ),
        dim=-2,
    )
    best = diag4.argmax(dim=-1)
    q = torch.take_along_dim(candidates, best[..., None, None].expand(*best.shape, 1, 4), dim=-2)[..., 0, :]
    q = q / torch.linalg.vector_norm(q, dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def random_rotation(
    *shape: int,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Uniform (Haar) random rotations of shape (*shape, 3, 3), via normalised Gaussian quaternions."""
    q = torch.randn(*shape, 4, generator=generator, dtype=torch.float64, device=device)
    return quaternion_to_rotation(q).to(dtype)


def geodesic_distance(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    """Angle of the relative rotation R1^T R2, in radians in [0, pi]: arccos((tr(R1^T R2) - 1) / 2).

    Args:
        R1, R2: (..., 3, 3) rotation matrices (broadcastable batch dims).

    Returns:
        (...) geodesic distance on SO(3).

    Why not arccos: d/dx arccos(x) = -1/sqrt(1 - x^2) is infinite at x = +-1, i.e. exactly at zero error
    (and at pi), so autograd returns inf/NaN at a perfect prediction, and arccos near 1 also loses half the
    digits (an angle of 1e-8 is lost in float64). We instead use the equivalent
    ``atan2(sin(theta), cos(theta))`` with cos(theta) = (tr(M) - 1) / 2 and
    sin(theta) = |vee(M - M^T)| / 2 (M = R1^T R2), which is exact for rotations, accurate at every angle,
    and whose gradient is bounded everywhere; at theta = 0 and theta = pi, where the distance has a kink,
    torch's zero-norm subgradient makes it 0 (finite) rather than NaN.
    """
    check_trailing_shape(R1, (3, 3), "R1")
    check_trailing_shape(R2, (3, 3), "R2")
    M = R1.transpose(-1, -2) @ R2
    cos_theta = (M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2] - 1) / 2
    axis_times_2sin = torch.stack(
        (M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]), dim=-1
    )
    sin_theta = torch.linalg.vector_norm(axis_times_2sin, dim=-1) / 2
    return torch.atan2(sin_theta, cos_theta)
