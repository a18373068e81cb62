"""Input checks and symmetrisation shared by the SPD functions."""

from __future__ import annotations

import torch
from torch import Tensor


def sym(x: Tensor) -> Tensor:
    """Symmetric part (x + x^T) / 2 of a batch of square matrices (..., n, n)."""
    return 0.5 * (x + x.mT)


def symmetry_tolerance(dtype: torch.dtype) -> float:
    """Relative tolerance on max|X - X^T| / max|X| below which X counts as symmetric.

    sqrt(machine epsilon): loose enough for products such as A A^T or W^T X W computed in floating point,
    tight enough to catch a matrix that was never meant to be symmetric.
    """
    return torch.finfo(dtype).eps ** 0.5


SPD_DTYPES = (torch.float32, torch.float64)


def check_spd_dtype(x: Tensor, name: str) -> None:
    """Raise ValueError unless ``x`` is float32 or float64, the precisions the SPD maths runs in."""
    if x.dtype not in SPD_DTYPES:
        raise ValueError(
            f"{name}: got dtype {x.dtype}; the SPD part (covariance, BiMap, ReEig, eigendecompositions, "
            "Cholesky) runs in float32 or float64, which half precision cannot replace: cast the input "
            "(x.float() or x.double()); in a cov2pose model set model.head_dtype=float32 or float64 (the "
            "backbone may still run in 16-bit mixed precision)"
        )


def check_square(x: Tensor, name: str = "input", n: int | None = None) -> None:
    """Raise ValueError unless ``x`` is a float32 / float64 tensor of shape (..., n, n)."""
    expected = "(..., n, n)" if n is None else f"(..., {n}, {n})"
    if not isinstance(x, Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor of shape {expected}, got {type(x).__name__}")
    if x.ndim < 2 or x.shape[-1] != x.shape[-2] or (n is not None and x.shape[-1] != n):
        raise ValueError(f"{name}: expected a tensor of shape {expected}, got shape {tuple(x.shape)}")
    if not x.is_floating_point():
        raise ValueError(f"{name}: expected a floating-point tensor of shape {expected}, got dtype {x.dtype}")
    check_spd_dtype(x, name)


def check_symmetric(x: Tensor, name: str = "input") -> float:
    """Raise ValueError unless ``x`` is a finite batch of symmetric matrices (..., n, n).

    Symmetry is judged per matrix, relative to the matrix's largest entry (see ``symmetry_tolerance``).
    Returns the largest relative asymmetry found (0.0: exactly symmetric, no need to symmetrise).
    """
    check_square(x, name)
    if x.numel() == 0:
        return 0.0
    x = x.detach()
    # Fast path for the common case (BiMap and covariance outputs are exactly symmetric): NaN fails the
    # equality, Inf makes the sum non-finite; a finite sum that overflows merely takes the full check below.
    if torch.equal(x, x.mT) and bool(torch.isfinite(x.sum())):
        return 0.0
    scale = x.abs().amax(dim=(-2, -1))
    relative = (x - x.mT).abs().amax(dim=(-2, -1)) / scale.clamp_min(torch.finfo(x.dtype).tiny)
    # NaN or Inf anywhere makes the relative asymmetry NaN, so one comparison checks both (one host sync).
    worst = float(relative.max())
    if not worst <= symmetry_tolerance(x.dtype):
        if not bool(torch.isfinite(scale).all()):
            raise ValueError(
                f"{name}: expected a finite symmetric matrix of shape (..., n, n); it contains NaN or Inf"
            )
        raise ValueError(
            f"{name}: expected a symmetric matrix of shape (..., n, n); max|X - X^T| / max|X| = {worst:.3g} "
            f"exceeds the tolerance {symmetry_tolerance(x.dtype):.3g} for {x.dtype}"
        )
    return worst
