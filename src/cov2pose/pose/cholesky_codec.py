"""The Cholesky pose codec of the paper (eq. 9): a pose (R, t) as an SPD(4) matrix S = L L^T with

    L = [[e^tx, 0,    0,    0              ],
         [u1,   e^ty, 0,    0              ],
         [u2,   v1,   e^tz, 0              ],
         [u3,   v2,   v3,   e^-(tx+ty+tz)  ]],

u = R[..., :, 0], v = R[..., :, 1] (the 6D representation). prod(diag L) = 1, so det S = 1 by construction.
Decoding (section 4.3) takes the Cholesky factor, reads t = log diag(L)[:3], u and v from the strictly lower
part, and maps (u, v) to SO(3) with Gram-Schmidt. The whole decode is differentiable (torch's Cholesky
backward); the L_44 entry is ignored by the decoder, so an SPD matrix with det != 1 still decodes.
"""

from __future__ import annotations

import torch

from ._checks import ENCODE_OVERFLOW_HINT, check_finite, check_trailing_shape, checked_cholesky
from .rotation import rotation_from_6d

# Where u and v sit in L (row, column) -- eq. 9.
_U_INDEX = ((1, 0), (2, 0), (3, 0))
_V_INDEX = ((2, 1), (3, 1), (3, 2))


def pose_to_cholesky_factor(u: torch.Tensor, v: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Build the lower-triangular L (..., 4, 4) of eq. 9 from u, v, t, each (..., 3)."""
    check_trailing_shape(u, (3,), "u")
    check_trailing_shape(v, (3,), "v")
    check_trailing_shape(t, (3,), "t")
    u, v, t = torch.broadcast_tensors(u, v, t)
    zero = torch.zeros_like(t[..., 0])
    ex, ey, ez = torch.exp(t).unbind(-1)
    e4 = torch.exp(-t.sum(-1))
    u1, u2, u3 = u.unbind(-1)
    v1, v2, v3 = v.unbind(-1)
    rows = (
        (ex, zero, zero, zero),
        (u1, ey, zero, zero),
        (u2, v1, ez, zero),
        (u3, v2, v3, e4),
    )
    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)


def cholesky_factor_to_pose(L: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Read (R, t, u, v) from a lower-triangular factor L (..., 4, 4) with positive diagonal.

    Returns R (..., 3, 3) = Gram-Schmidt(u, v), t (..., 3) = log diag(L)[:3], and the raw u, v (..., 3).
    """
    check_trailing_shape(L, (4, 4), "L")
    if bool((torch.diagonal(L, dim1=-2, dim2=-1)[..., :3] <= 0).any()):
        raise ValueError("L: expected a lower-triangular (..., 4, 4) factor with a positive diagonal")
    return factor_to_pose_unchecked(L)


def factor_to_pose_unchecked(
    L: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`cholesky_factor_to_pose` without the check of the diagonal: no data-dependent branch, so that
    ``torch.export`` can trace it (a non-positive diagonal gives a non-finite t instead of an error)."""
    t = torch.log(torch.diagonal(L, dim1=-2, dim2=-1)[..., :3])
    u = torch.stack([L[..., i, j] for i, j in _U_INDEX], dim=-1)
    v = torch.stack([L[..., i, j] for i, j in _V_INDEX], dim=-1)
    return rotation_from_6d(u, v), t, u, v


def encode_pose(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Pose -> SPD(4) matrix S = L L^T of eq. 9.

    Args:
        R: (..., 3, 3) rotation matrix; its first two columns are stored (it is not re-orthonormalised).
        t: (..., 3) translation, normally already normalised by a :class:`TranslationNormalizer`
            (it enters through exp, so raw millimetres would overflow).

    Returns:
        (..., 4, 4) symmetric positive definite matrix with determinant 1.
    """
    check_trailing_shape(R, (3, 3), "R")
    check_trailing_shape(t, (3,), "t")
    L = pose_to_cholesky_factor(R[..., :, 0], R[..., :, 1], t)
    S = L @ L.transpose(-1, -2)
    check_finite(S, "encoded pose", ENCODE_OVERFLOW_HINT)
    return S


def decode_pose(S: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """SPD(4) matrix -> pose through a differentiable Cholesky decomposition (section 4.3).

    Args:
        S: (..., 4, 4) symmetric positive definite matrix (e.g. the SPD head's output).

    Returns:
        R (..., 3, 3) in SO(3), t (..., 3), u (..., 3), v (..., 3); u and v are the raw Cholesky entries
        (not orthonormalised) that the loss regularises.

    Raises:
        ValueError: wrong shape, NaN/Inf entries, a non-symmetric matrix, or batch elements that are not
            positive definite (listed by index) -- never a silent NaN.
    """
    L = checked_cholesky(S, 4, "S")
    return cholesky_factor_to_pose(L)
