"""Matrix functions of symmetric matrices, f(X) = U f(diag(lambda)) U^T, with exact gradients.

Every function here is one autograd Function whose backward is the Daleckii-Krein formula

    dL/dX = U (F o (U^T sym(G) U)) U^T,   F_ij = (f(l_i) - f(l_j)) / (l_i - l_j),  F_ii = f'(l_i),

with the Loewner matrix F of first divided differences. Plain autograd through ``torch.linalg.eigh`` divides
by l_i - l_j itself and is NaN for repeated eigenvalues and inaccurate for near-repeated ones (the null space
of a rank-deficient covariance); F has no such division: each f below has a closed form for its divided
differences that stays accurate as l_i -> l_j, and uses f'(l) in the limit.

All functions accept arbitrary batch dimensions (..., n, n), float32 and float64, check that the input is a
finite symmetric matrix (ValueError otherwise), and use its symmetric part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from cov2pose.spd._checks import check_symmetric, sym
from cov2pose.spd.eigh import symmetric_eigh

__all__ = ["expeig", "invsqrtm", "logeig", "reeig", "sqrtm"]


def _pairs(eigenvalues: Tensor) -> tuple[Tensor, Tensor]:
    """(l_i, l_j) as broadcastable (..., n, 1) and (..., 1, n)."""
    return eigenvalues.unsqueeze(-1), eigenvalues.unsqueeze(-2)


def _ordered_pairs(eigenvalues: Tensor) -> tuple[Tensor, Tensor]:
    """(min(l_i, l_j), max(l_i, l_j)) over all pairs, so each Loewner matrix comes out exactly symmetric."""
    a, b = _pairs(eigenvalues)
    return torch.minimum(a, b), torch.maximum(a, b)


class _Spectrum:
    """A scalar function f of the eigenvalues: values f(l) and the Loewner matrix of divided differences."""

    name = "f"
    needs_positive = False

    def values(self, eigenvalues: Tensor) -> Tensor:
        raise NotImplementedError

    def loewner(self, eigenvalues: Tensor) -> Tensor:
        raise NotImplementedError

    def check(self, eigenvalues: Tensor) -> None:
        if self.needs_positive and eigenvalues.numel() > 0:
            smallest = float(eigenvalues.min())
            if not smallest > 0:
                raise ValueError(
                    f"{self.name}: expected a symmetric positive definite matrix of shape (..., n, n); "
                    f"its smallest eigenvalue is {smallest:.3g} (apply reeig first to lift small eigenvalues)"
                )


class _Clamp(_Spectrum):
    """f(l) = max(l, eps); f'(l) = 1 for l > eps and 0 below, the derivative at the kink taken as 0."""

    name = "reeig"

    def __init__(self, eps: float) -> None:
        self.eps = eps

    def values(self, eigenvalues: Tensor) -> Tensor:
        return eigenvalues.clamp_min(self.eps)

    def loewner(self, eigenvalues: Tensor, rows: slice = slice(None)) -> Tensor:
        """The Loewner matrix (..., n, n), or only its ``rows`` (..., k, n)."""
        # Both above eps: (a - b) / (a - b) is exactly 1; both at or below: exactly 0; one on each side: the
        # true secant (a - eps) / (a - b), whose denominator exceeds its numerator. No cancellation anywhere.
        a, b = eigenvalues[..., rows].unsqueeze(-1), eigenvalues.unsqueeze(-2)
        fa, fb = a.clamp_min(self.eps), b.clamp_min(self.eps)
        difference = a - b
        equal = difference == 0
        secant = (fa - fb) / torch.where(equal, torch.ones_like(difference), difference)
        slope = (a > self.eps).to(eigenvalues.dtype).expand_as(secant)
        return torch.where(equal, slope, secant)


class _Log(_Spectrum):
    name = "logeig"
    needs_positive = True

    def values(self, eigenvalues: Tensor) -> Tensor:
        return eigenvalues.log()

    def loewner(self, eigenvalues: Tensor) -> Tensor:
        # (log hi - log lo) / (hi - lo) = log1p(d / lo) / d, d = hi - lo; d is exact when hi and lo are close.
        lo, hi = _ordered_pairs(eigenvalues)
        d = hi - lo
        equal = d == 0
        safe_d = torch.where(equal, torch.ones_like(d), d)
        return torch.where(equal, 1.0 / lo, torch.log1p(d / lo) / safe_d)


class _Exp(_Spectrum):
    name = "expeig"

    def check(self, eigenvalues: Tensor) -> None:
        # Refused rather than clamped: a clamped exponential would be a silently wrong matrix.
        limit = math.log(torch.finfo(eigenvalues.dtype).max)
        largest = float(eigenvalues.max()) if eigenvalues.numel() > 0 else -math.inf
        if not largest <= limit:
            raise ValueError(
                f"expeig: the largest eigenvalue {largest:.6g} exceeds log(max {eigenvalues.dtype}) = "
                f"{limit:.6g}, so its exponential overflows to inf; scale the input down or use float64"
            )

    def values(self, eigenvalues: Tensor) -> Tensor:
        return eigenvalues.exp()

    def loewner(self, eigenvalues: Tensor) -> Tensor:
        # (e^hi - e^lo) / (hi - lo) = e^hi (-expm1(-d)) / d: the second factor lies in (0, 1], so a very
        # negative lo (e^lo subnormal or 0, e^d inf) cannot make 0 * inf; e^hi is finite after the check.
        lo, hi = _ordered_pairs(eigenvalues)
        d = hi - lo
        equal = d == 0
        safe_d = torch.where(equal, torch.ones_like(d), d)
        return hi.exp() * torch.where(equal, torch.ones_like(d), -torch.expm1(-d) / safe_d)


class _Sqrt(_Spectrum):
    name = "sqrtm"
    needs_positive = True

    def values(self, eigenvalues: Tensor) -> Tensor:
        return eigenvalues.sqrt()

    def loewner(self, eigenvalues: Tensor) -> Tensor:
        # (sqrt a - sqrt b) / (a - b) = 1 / (sqrt a + sqrt b): exact, and 1 / (2 sqrt a) = f'(a) at a = b.
        sa, sb = _pairs(eigenvalues.sqrt())
        return 1.0 / (sa + sb)


class _InvSqrt(_Spectrum):
    name = "invsqrtm"
    needs_positive = True

    def values(self, eigenvalues: Tensor) -> Tensor:
        return eigenvalues.rsqrt()

    def loewner(self, eigenvalues: Tensor) -> Tensor:
        # (a^-1/2 - b^-1/2) / (a - b) = -1 / (sqrt a sqrt b (sqrt a + sqrt b)); -a^-3/2 / 2 = f'(a) at a = b.
        sa, sb = _pairs(eigenvalues.sqrt())
        return -1.0 / (sa * sb * (sa + sb))


class _SpectralFunction(torch.autograd.Function):
    """(X symmetric (..., n, n), spectrum) -> (f(X) (..., n, n), eigenvalues of X (..., n), no gradient)."""

    @staticmethod
    def forward(ctx, x: Tensor, spectrum: _Spectrum) -> tuple[Tensor, Tensor]:
        eigenvalues, eigenvectors = symmetric_eigh(x)
        spectrum.check(eigenvalues)
        y = (eigenvectors * spectrum.values(eigenvalues).unsqueeze(-2)) @ eigenvectors.mT
        ctx.spectrum = spectrum
        ctx.save_for_backward(eigenvalues, eigenvectors)
        ctx.mark_non_differentiable(eigenvalues)
        return y, eigenvalues

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_y: Tensor, _grad_eigenvalues: Tensor) -> tuple[Tensor, None]:
        eigenvalues, eigenvectors = ctx.saved_tensors
        inner = eigenvectors.mT @ sym(grad_y) @ eigenvectors
        return eigenvectors @ (ctx.spectrum.loewner(eigenvalues) * inner) @ eigenvectors.mT, None


class _ReEigFunction(torch.autograd.Function):
    """(X symmetric (..., n, n), eps, counts) -> (max(X, eps) (..., n, n), eigenvalues (..., n), no gradient).

    Fills ``counts`` with "lifted" (eigenvalues below eps) and "all_above" (matrices with none at or below).

    The same result and gradient as ``_SpectralFunction`` with ``_Clamp``, computed through the smaller of the
    two eigenvector blocks: with S the k_lo eigenvalues at or below eps (or the k_hi above it, whichever is
    fewer, taken over the batch),

        Y = X + U_S diag(eps - l)_+ U_S^T        or    Y = eps I + U_S diag(l - eps)_+ U_S^T,

    and in the backward pass the Loewner matrix (or 1 minus it) vanishes outside the rows and columns of S,
    so k n^2 instead of n^3 flops per product. The first form also keeps X's unlifted part exactly.
    """

    @staticmethod
    def forward(ctx, x: Tensor, eps: float, counts: dict[str, int]) -> tuple[Tensor, Tensor]:
        eigenvalues, eigenvectors = symmetric_eigh(x)
        n = x.shape[-1]
        low_counts = (eigenvalues <= eps).sum(-1)
        summary = [low_counts.max(), n - low_counts.min(), (eigenvalues < eps).sum(), (low_counts == 0).sum()]
        k_low, k_high, counts["lifted"], counts["all_above"] = torch.stack(summary).tolist()  # one host sync
        block = slice(0, k_low) if k_low <= k_high else slice(n - k_high, n)
        u_s = eigenvectors[..., block]
        if k_low <= k_high:
            lift = (eps - eigenvalues[..., block]).clamp_min(0)
            y = x + (u_s * lift.unsqueeze(-2)) @ u_s.mT
        else:
            excess = (eigenvalues[..., block] - eps).clamp_min(0)
            y = (u_s * excess.unsqueeze(-2)) @ u_s.mT
            y.diagonal(dim1=-2, dim2=-1).add_(eps)
        ctx.eps, ctx.block, ctx.complement = eps, block, k_low <= k_high
        ctx.save_for_backward(eigenvalues, eigenvectors)
        ctx.mark_non_differentiable(eigenvalues)
        return y, eigenvalues

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_y: Tensor, _grad_eigenvalues: Tensor) -> tuple[Tensor, None, None]:
        eigenvalues, eigenvectors = ctx.saved_tensors
        grad = sym(grad_y)
        block = ctx.block
        if block.stop == block.start:
            return (grad if ctx.complement else torch.zeros_like(grad)), None, None
        u_s = eigenvectors[..., block]
        # Rows S of the Loewner matrix F (or of 1 - F): zero outside rows and columns S.
        weights = _Clamp(ctx.eps).loewner(eigenvalues, rows=block)
        if ctx.complement:
            weights = 1.0 - weights
        rows = weights * ((grad @ u_s).mT @ eigenvectors)  # (..., k, n): rows S of weights o (U^T G U)
        half = u_s @ (rows @ eigenvectors.mT)  # U_S rows U^T
        inner = u_s @ (rows[..., :, block] @ u_s.mT)  # the (S, S) block, counted twice in half + half^T
        product = half + half.mT - inner  # U (weights o U^T G U) U^T
        return (grad - product if ctx.complement else product), None, None


def _symmetric_part(x: Tensor, name: str) -> Tensor:
    """Check x (ValueError) and return its symmetric part, x itself when it is exactly symmetric."""
    return x if check_symmetric(x, f"{name} input") == 0 else sym(x)


def _apply(x: Tensor, spectrum: _Spectrum) -> Tensor:
    return _SpectralFunction.apply(_symmetric_part(x, spectrum.name), spectrum)[0]


def _check_eps(eps: float) -> float:
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not math.isfinite(eps) or eps <= 0:
        raise ValueError(f"reeig: eps must be a positive finite number, got {eps!r}")
    return float(eps)


@dataclass(frozen=True)
class _ReEigStats:
    """What one ReEig call saw: ``lifted_fraction`` of all eigenvalues were below eps;
    ``shortcut_would_help`` is False when every matrix had an eigenvalue at or below eps (so a Cholesky
    attempt could not have spared any eigendecomposition). The ``ReEig`` module records both."""

    lifted_fraction: float
    shortcut_would_help: bool


def reeig(x: Tensor, eps: float = 1e-4, *, use_shortcut: bool = True) -> Tensor:
    """Eigenvalue rectification (paper eq. 3): (..., n, n) -> U max(diag(lambda), eps) U^T (..., n, n).

    With ``use_shortcut`` a Cholesky factorisation of X - eps I decides, per matrix, whether all eigenvalues
    already exceed eps; those matrices are returned unchanged (the function is the identity there, and so is
    its gradient) and only the others pay for an eigendecomposition. Either way the result is the same up to
    rounding; it never aliases ``x``. The gradient is exact for repeated eigenvalues and for eigenvalues on
    both sides of eps (derivative 1 above eps, 0 at or below). The :class:`~cov2pose.spd.ReEig` module also
    records the fraction of eigenvalues it lifted.
    """
    return _reeig_with_stats(x, eps, use_shortcut=use_shortcut)[0]


def _reeig_with_stats(
    x: Tensor, eps: float = 1e-4, *, use_shortcut: bool = True
) -> tuple[Tensor, _ReEigStats]:
    """:func:`reeig` and what it saw (for the ``ReEig`` module): (Y (..., n, n), _ReEigStats)."""
    y, stats = _reeig_unchecked(_symmetric_part(x, "reeig"), _check_eps(eps), use_shortcut)
    return (y.clone() if y is x else y), stats


def _reeig_unchecked(x: Tensor, eps: float, use_shortcut: bool) -> tuple[Tensor, _ReEigStats]:
    """``_reeig_with_stats`` for x already known to be finite and symmetric; may return x itself."""
    n = x.shape[-1]
    flat = x.reshape(-1, n, n)
    if flat.shape[0] == 0:
        return x, _ReEigStats(0.0, True)
    passed_cholesky = False
    if use_shortcut:
        shifted = flat.detach().clone()
        shifted.diagonal(dim1=-2, dim2=-1).sub_(eps)
        # upper=True factors the row-major buffer as LAPACK's column-major lower factor: no transposed copy.
        not_above_eps = torch.linalg.cholesky_ex(shifted, upper=True).info != 0
        todo = not_above_eps.nonzero().squeeze(-1)
        if todo.numel() == 0:
            return x, _ReEigStats(0.0, True)
        passed_cholesky = todo.numel() < flat.shape[0]
    else:
        todo = torch.arange(flat.shape[0], device=x.device)
    counts: dict[str, int] = {}
    if todo.numel() == flat.shape[0]:
        rectified, _ = _ReEigFunction.apply(flat, eps, counts)
    else:
        part, _ = _ReEigFunction.apply(flat.index_select(0, todo), eps, counts)
        rectified = flat.index_copy(0, todo, part)
    stats = _ReEigStats(counts["lifted"] / (flat.shape[0] * n), passed_cholesky or counts["all_above"] > 0)
    return rectified.reshape(x.shape), stats


def logeig(x: Tensor) -> Tensor:
    """Matrix logarithm of SPD matrices: (..., n, n) -> U log(diag(lambda)) U^T (..., n, n).

    Raises ValueError if an eigenvalue is not positive.
    """
    return _apply(x, _Log())


def expeig(x: Tensor) -> Tensor:
    """Matrix exponential of symmetric matrices: (..., n, n) -> U exp(diag(lambda)) U^T (..., n, n).

    Raises ValueError if an eigenvalue's exponential overflows the dtype (above ~88.7 in float32, ~709.8 in
    float64).
    """
    return _apply(x, _Exp())


def sqrtm(x: Tensor) -> Tensor:
    """Matrix square root of SPD matrices: (..., n, n) -> U diag(lambda)^(1/2) U^T (..., n, n).

    Raises ValueError if an eigenvalue is not positive (the gradient is unbounded at 0).
    """
    return _apply(x, _Sqrt())


def invsqrtm(x: Tensor) -> Tensor:
    """Inverse matrix square root of SPD matrices: (..., n, n) -> U diag(lambda)^(-1/2) U^T (..., n, n).

    Raises ValueError if an eigenvalue is not positive.
    """
    return _apply(x, _InvSqrt())
