"""A symmetric eigendecomposition that never returns NaN silently.

LAPACK's divide-and-conquer ``syevd`` occasionally fails to converge on ill-conditioned input or on input with
many repeated eigenvalues. A tiny symmetric perturbation (relative size 1e-12..1e-6 of the matrix' scale in
float64) moves the matrix off the bad set while changing the result by far less than the data's own noise.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cov2pose.spd._checks import check_spd_dtype

__all__ = ["EighConvergenceError", "symmetric_eigh"]

# Jitter sizes, in units of machine epsilon times the matrix' largest entry.
_JITTER_STEPS = (1e3, 1e5, 1e7)


class EighConvergenceError(RuntimeError):
    """``torch.linalg.eigh`` failed on a matrix even after symmetric jitter."""


def _eigh_or_none(x: Tensor) -> tuple[Tensor, Tensor] | None:
    try:
        eigenvalues, eigenvectors = torch.linalg.eigh(x)
    except torch.linalg.LinAlgError:
        return None
    # A breakdown that LAPACK does not report shows up in the eigenvalues; checking them is cheap.
    if not bool(torch.isfinite(eigenvalues).all()):
        return None
    return eigenvalues, eigenvectors


def _symmetric_noise(x: Tensor, attempt: int) -> Tensor:
    # Deterministic noise, so that a retried forward pass is reproducible.
    generator = torch.Generator(device="cpu").manual_seed(12345 + attempt)
    noise = torch.randn(x.shape, generator=generator, dtype=torch.float64).to(device=x.device, dtype=x.dtype)
    return 0.5 * (noise + noise.mT)


def _eigh_single_with_jitter(x: Tensor) -> tuple[Tensor, Tensor]:
    scale = x.abs().amax().clamp_min(torch.finfo(x.dtype).tiny)
    for attempt, step in enumerate(_JITTER_STEPS):
        jitter = _symmetric_noise(x, attempt) * (step * torch.finfo(x.dtype).eps * scale)
        result = _eigh_or_none(x + jitter)
        if result is not None:
            return result
    raise EighConvergenceError(
        f"torch.linalg.eigh did not converge on a {tuple(x.shape)} {x.dtype} matrix "
        f"(max |entry| {float(scale):.3g}), not even with symmetric jitter of up to "
        f"{_JITTER_STEPS[-1]:.0e} x eps x max|entry|; "
        "the input is probably degenerate beyond repair (check the features feeding it)"
    )


def symmetric_eigh(x: Tensor) -> tuple[Tensor, Tensor]:
    """Symmetric eigendecomposition: (..., n, n) -> eigenvalues (..., n) ascending, eigenvectors (..., n, n).

    Only the matrices on which ``torch.linalg.eigh`` fails (an exception or non-finite output) are retried
    with a tiny deterministic symmetric jitter; the others keep their exact decomposition. Raises
    ``EighConvergenceError`` if a matrix still fails. Input must be finite (checked by the callers).
    """
    check_spd_dtype(x, "symmetric_eigh input")
    result = _eigh_or_none(x)
    if result is not None:
        return result
    flat = x.reshape(-1, *x.shape[-2:])
    eigenvalues = flat.new_empty(flat.shape[:-1])
    eigenvectors = torch.empty_like(flat)
    for index in range(flat.shape[0]):
        single = _eigh_or_none(flat[index])
        if single is None:
            single = _eigh_single_with_jitter(flat[index])
        eigenvalues[index], eigenvectors[index] = single
    return eigenvalues.reshape(x.shape[:-1]), eigenvectors.reshape(x.shape)
