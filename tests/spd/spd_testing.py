"""Shared constructions for the cov2pose.spd tests (deterministic, float64 unless asked)."""

from __future__ import annotations

import torch
from torch import Tensor


def generator(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def random_orthogonal(n: int, seed: int = 0, dtype: torch.dtype = torch.float64) -> Tensor:
    q, r = torch.linalg.qr(torch.randn(n, n, generator=generator(seed), dtype=torch.float64))
    return (q * torch.sign(torch.diagonal(r))).to(dtype)


def with_spectrum(eigenvalues, seed: int = 0, dtype: torch.dtype = torch.float64) -> Tensor:
    """Q diag(eigenvalues) Q^T with a random orthogonal Q, exactly symmetrised."""
    values = torch.as_tensor(eigenvalues, dtype=torch.float64)
    q = random_orthogonal(values.numel(), seed)
    x = (q * values) @ q.T
    return (0.5 * (x + x.T)).to(dtype)


def sample_covariance(n: int, samples: int, seed: int = 0, dtype: torch.dtype = torch.float64) -> Tensor:
    """Unbiased covariance of `samples` Gaussian samples in R^n: rank min(samples - 1, n)."""
    data = torch.randn(samples, n, generator=generator(seed), dtype=torch.float64)
    centered = data - data.mean(0)
    x = centered.T @ centered / (samples - 1)
    return (0.5 * (x + x.T)).to(dtype)


def random_symmetric(n: int, seed: int = 0, dtype: torch.dtype = torch.float64, batch=()) -> Tensor:
    a = torch.randn(*batch, n, n, generator=generator(seed), dtype=torch.float64)
    return (0.5 * (a + a.mT)).to(dtype)


def directional_check(fn, x: Tensor, seed: int = 1, step: float = 1e-6) -> tuple[float, float]:
    """(autograd, central finite difference) of <G, fn(X)> along a random symmetric direction H."""
    n = x.shape[-1]
    g = random_symmetric(n, seed, x.dtype, x.shape[:-2])
    h = random_symmetric(n, seed + 1, x.dtype, x.shape[:-2])
    h = h / h.norm()
    xr = x.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad((fn(xr) * g).sum(), xr)
    analytic = float((grad * h).sum())
    with torch.no_grad():
        numeric = float(((fn(x + step * h) - fn(x - step * h)) * g).sum() / (2 * step))
    return analytic, numeric


def plain_reeig(x: Tensor, eps: float) -> Tensor:
    """The naive baseline: plain autograd through eigh -> clamp -> reconstruct."""
    eigenvalues, eigenvectors = torch.linalg.eigh(x)
    return (eigenvectors * eigenvalues.clamp_min(eps).unsqueeze(-2)) @ eigenvectors.mT
