"""The Euler-angle variant of the pose codec (supplementary C): a pose as an SPD(3) matrix S = L L^T with

    L = [[e^θx, 0,    0   ],
         [tx,   e^θy, 0   ],
         [ty,   tz,   e^θz]].

Euler convention (documented once, used everywhere here): roll θx, pitch θy, yaw θz as EXTRINSIC rotations
about the fixed camera axes x, then y, then z, i.e.

    R = Rz(θz) @ Ry(θy) @ Rx(θx)

(equivalently intrinsic z-y'-x''; scipy's ``Rotation.from_euler("xyz", [θx, θy, θz])``).

Angle ranges: :func:`rotation_to_euler` returns the principal values θx, θz in [-pi, pi] and
θy in [-pi/2, pi/2]. The paper states θ in [0, 2pi)^3, so :func:`encode_pose_euler` by default wraps each
angle into [0, 2pi) before exponentiating (``angle_range="0..2pi"``); ``angle_range="-pi..pi"`` keeps the
principal values (smaller diagonal entries, e^±pi instead of up to e^2pi). :func:`decode_pose_euler` returns
the raw decoded angles log(diag L), any real number; R is 2pi-periodic in each, so decoding needs no wrapping.

Gimbal lock (cos θy = 0) makes θx and θz individually undetermined; there :func:`rotation_to_euler` sets
θx = 0 and puts the whole remaining rotation into θz. This is one of the discontinuities of this variant.
"""

from __future__ import annotations

import math

import torch

from ._checks import ENCODE_OVERFLOW_HINT, check_finite, check_trailing_shape, checked_cholesky

ANGLE_RANGES = ("0..2pi", "-pi..pi")

# cos(pitch) below this counts as gimbal lock in rotation_to_euler.
_GIMBAL_EPS = 1e-6


def euler_to_rotation(angles: torch.Tensor) -> torch.Tensor:
    """(..., 3) angles (θx, θy, θz) in radians -> (..., 3, 3) R = Rz(θz) Ry(θy) Rx(θx)."""
    check_trailing_shape(angles, (3,), "angles")
    cx, cy, cz = torch.cos(angles).unbind(-1)
    sx, sy, sz = torch.sin(angles).unbind(-1)
    return torch.stack(
        (
            torch.stack((cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx), -1),
            torch.stack((sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx), -1),
            torch.stack((-sy, cy * sx, cy * cx), -1),
        ),
        dim=-2,
    )


def rotation_to_euler(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation -> (..., 3) principal angles (θx, θy, θz); inverse of :func:`euler_to_rotation`.

    θx, θz in [-pi, pi], θy in [-pi/2, pi/2]; at gimbal lock θx = 0 (see the module docstring).
    """
    check_trailing_shape(R, (3, 3), "R")
    cos_pitch = torch.hypot(R[..., 0, 0], R[..., 1, 0])
    pitch = torch.atan2(-R[..., 2, 0], cos_pitch)
    locked = cos_pitch < _GIMBAL_EPS
    roll = torch.where(locked, torch.zeros_like(pitch), torch.atan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = torch.where(
        locked, torch.atan2(-R[..., 0, 1], R[..., 1, 1]), torch.atan2(R[..., 1, 0], R[..., 0, 0])
    )
    return torch.stack((roll, pitch, yaw), dim=-1)


def wrap_angles(angles: torch.Tensor, angle_range: str = "0..2pi") -> torch.Tensor:
    """Wrap angles into [0, 2pi) (``"0..2pi"``) or [-pi, pi) (``"-pi..pi"``)."""
    if angle_range not in ANGLE_RANGES:
        raise ValueError(f"angle_range: expected one of {ANGLE_RANGES}, got {angle_range!r}")
    two_pi = 2 * math.pi
    offset = 0.0 if angle_range == "0..2pi" else math.pi
    wrapped = torch.remainder(angles + offset, two_pi)
    # remainder of a tiny negative number rounds to exactly 2pi; keep the interval half-open
    wrapped = torch.where(wrapped >= two_pi, wrapped - two_pi, wrapped)
    return wrapped - offset


def euler_pose_to_cholesky_factor(angles: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """(..., 3) angles and (..., 3) translation -> lower-triangular L (..., 3, 3) of supplementary C."""
    check_trailing_shape(angles, (3,), "angles")
    check_trailing_shape(t, (3,), "t")
    angles, t = torch.broadcast_tensors(angles, t)
    zero = torch.zeros_like(t[..., 0])
    ex, ey, ez = torch.exp(angles).unbind(-1)
    tx, ty, tz = t.unbind(-1)
    return torch.stack(
        (torch.stack((ex, zero, zero), -1), torch.stack((tx, ey, zero), -1), torch.stack((ty, tz, ez), -1)),
        dim=-2,
    )


def encode_pose_euler(R: torch.Tensor, t: torch.Tensor, angle_range: str = "0..2pi") -> torch.Tensor:
    """Pose -> SPD(3) matrix S = L L^T with Euler angles on the diagonal of L.

    Args:
        R: (..., 3, 3) rotation matrix.
        t: (..., 3) (normalised) translation.
        angle_range: ``"0..2pi"`` (paper) or ``"-pi..pi"``; see the module docstring.

    Returns:
        (..., 3, 3) SPD matrix.
    """
    check_trailing_shape(R, (3, 3), "R")
    check_trailing_shape(t, (3,), "t")
    angles = wrap_angles(rotation_to_euler(R), angle_range)
    L = euler_pose_to_cholesky_factor(angles, t)
    S = L @ L.transpose(-1, -2)
    check_finite(S, "encoded pose", ENCODE_OVERFLOW_HINT)
    return S


def decode_pose_euler(S: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """SPD(3) matrix -> (R (..., 3, 3), t (..., 3), angles (..., 3)) through a differentiable Cholesky.

    angles = log(diag L) are returned unwrapped; R = euler_to_rotation(angles).

    Raises:
        ValueError: wrong shape, NaN/Inf, non-symmetric or non-positive-definite batch elements (named).
    """
    L = checked_cholesky(S, 3, "S")
    angles = torch.log(torch.diagonal(L, dim1=-2, dim2=-1))
    t = torch.stack((L[..., 1, 0], L[..., 2, 0], L[..., 2, 1]), dim=-1)
    return euler_to_rotation(angles), t, angles
