"""SPD network layers: thin nn.Module wrappers around ``cov2pose.spd.functional``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import torch
from torch import Tensor, nn
from torch.autograd.function import once_differentiable

from cov2pose.spd._checks import check_spd_dtype, check_square, sym, symmetry_tolerance
from cov2pose.spd.functional import _check_eps, _reeig_unchecked, _reeig_with_stats, logeig
from cov2pose.spd.stiefel import Stiefel, StiefelParameter

__all__ = ["BiMap", "LogEig", "ReEig", "SPDNet"]


class _Congruence(torch.autograd.Function):
    """(X symmetric (..., n, n), W (n, p)) -> W^T X W (..., p, p), differentiated for symmetric X.

    Keeps Z = X W from the forward pass: for symmetric X and the symmetric part S of the output gradient,
    dL/dW = 2 sum_batch Z S and dL/dX = W S W^T, a third fewer flops than autograd through two matmuls (which
    also needs X itself, the largest tensor, kept alive).
    """

    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor) -> Tensor:
        # X @ W first: a batch of (n, n) @ (n, p) folds into one large GEMM without copying X.
        z = x @ weight
        ctx.save_for_backward(z, weight)
        return weight.mT @ z

    @staticmethod
    @once_differentiable
    def backward(ctx, grad: Tensor) -> tuple[Tensor | None, Tensor | None]:
        z, weight = ctx.saved_tensors
        grad = sym(grad)
        grad_x = grad_weight = None
        if ctx.needs_input_grad[0]:
            # W S W^T = (S W^T)^T W^T for symmetric S: both products fold into single GEMMs and the result
            # comes out contiguous (W @ (...) would transpose-copy the (n, n) result).
            grad_x = (grad @ weight.mT).mT @ weight.mT
        if ctx.needs_input_grad[1]:
            grad_weight = 2.0 * _sum_products(z, grad)
        return grad_x, grad_weight


def _sum_products(z: Tensor, grad: Tensor) -> Tensor:
    """sum over batch of z_b @ grad_b for z (..., n, p), grad (..., p, p) -> (n, p), as one GEMM."""
    n, p = z.shape[-2:]
    # [z_1 ... z_B] (n, B p) @ [grad_1; ...; grad_B] (B p, p)
    stacked_z = z.reshape(-1, n, p).transpose(0, 1).reshape(n, -1)
    return stacked_z @ grad.reshape(-1, p)


def _symmetric_output(y: Tensor) -> Tensor:
    """sym(W^T X W), checked: its asymmetry W^T (X - X^T) W reveals an asymmetric or non-finite X at the
    cost of a (p, p) pass instead of an (n, n) one."""
    if y.numel() == 0:
        return y
    transposed = y.mT.contiguous()  # the one strided pass; everything after runs on contiguous memory
    with torch.no_grad():
        scale = y.abs().amax(dim=(-2, -1)).clamp_min(torch.finfo(y.dtype).tiny)
        worst = float(((y - transposed).abs().amax(dim=(-2, -1)) / scale).max())
    if not worst <= symmetry_tolerance(y.dtype):
        if not bool(torch.isfinite(y).all()):
            raise ValueError("BiMap: expected a finite symmetric input (..., n, n); it contains NaN or Inf")
        raise ValueError(
            "BiMap: expected a symmetric input (..., n, n); the output W^T X W is asymmetric by "
            f"{worst:.3g} relative to its largest entry (tolerance {symmetry_tolerance(y.dtype):.3g})"
        )
    return 0.5 * (y + transposed)


class BiMap(nn.Module):
    """Bilinear mapping Y = W^T X W (paper eq. 2): (..., n_in, n_in) -> (..., n_out, n_out).

    ``weight`` is a StiefelParameter (n_in, n_out), W^T W = I, initialised Haar-uniformly on the manifold
    (through ``torch``'s default generator, so ``torch.manual_seed`` makes it reproducible). X must be
    symmetric: an asymmetric (or non-finite) X shows in W^T X W, which raises ValueError beyond rounding
    level (an asymmetry invisible through W would not be caught).
    """

    def __init__(self, n_in: int, n_out: int, *, dtype: torch.dtype | None = None, device=None) -> None:
        super().__init__()
        if not (isinstance(n_in, int) and isinstance(n_out, int)) or not 1 <= n_out <= n_in:
            raise ValueError(
                f"BiMap: expected integers 1 <= n_out <= n_in, got n_in={n_in!r}, n_out={n_out!r}"
            )
        if dtype is not None:
            check_spd_dtype(torch.empty(0, dtype=dtype), "BiMap dtype")
        self.n_in, self.n_out = n_in, n_out
        self.weight = StiefelParameter(Stiefel().random(n_in, n_out, dtype=dtype, device=device))

    def forward(self, x: Tensor) -> Tensor:
        check_square(x, "BiMap input", self.n_in)
        if x.dtype != self.weight.dtype:
            check_spd_dtype(self.weight, "BiMap weight")
            raise ValueError(
                f"BiMap input: dtype {x.dtype} differs from the weight's {self.weight.dtype}; cast one to "
                "the other (the SPD head's dtype: model.head_dtype in a cov2pose model)"
            )
        return _symmetric_output(_Congruence.apply(x, self.weight))

    def extra_repr(self) -> str:
        return f"n_in={self.n_in}, n_out={self.n_out}"


class ReEig(nn.Module):
    """Eigenvalue rectification max(lambda, eps) (paper eq. 3): (..., n, n) -> (..., n, n).

    ``last_lifted_fraction`` is the fraction of eigenvalues lifted in the last forward pass (0.0 where the
    Cholesky shortcut found all eigenvalues above eps).

    The Cholesky shortcut (see :func:`~cov2pose.spd.reeig`) is skipped for a batch when, in the previous
    batch, every matrix had an eigenvalue at or below eps (rank-deficient input keeps it so: the attempt would
    only cost time); it is tried again as soon as one matrix has all eigenvalues above eps. This only decides
    which of two equal computations runs. ``adaptive_shortcut=False`` always tries it.
    """

    def __init__(self, eps: float = 1e-4, *, adaptive_shortcut: bool = True) -> None:
        super().__init__()
        self.eps = _check_eps(eps)
        self.adaptive_shortcut = adaptive_shortcut
        self.last_lifted_fraction = 0.0
        self._try_shortcut = True

    def forward(self, x: Tensor) -> Tensor:
        return self._record(*_reeig_with_stats(x, self.eps, use_shortcut=self._try_shortcut))

    def _forward_symmetric(self, x: Tensor) -> Tensor:
        """forward for x known to be finite and exactly symmetric (a BiMap output): skips the input check."""
        return self._record(*_reeig_unchecked(x, self.eps, self._try_shortcut))

    def _record(self, y: Tensor, stats) -> Tensor:
        self.last_lifted_fraction = stats.lifted_fraction
        self._try_shortcut = stats.shortcut_would_help or not self.adaptive_shortcut
        return y

    def extra_repr(self) -> str:
        return f"eps={self.eps:g}"


class LogEig(nn.Module):
    """Matrix logarithm of SPD matrices (the Log-Euclidean map): (..., n, n) -> (..., n, n)."""

    def forward(self, x: Tensor) -> Tensor:
        return logeig(x)


class SPDNet(nn.Module):
    """A stack of BiMap + ReEig blocks (paper eq. 5): (..., dims[0], dims[0]) -> (..., dims[-1], dims[-1]).

    ``bimap_layers[l]`` and ``reeig_layers[l]`` are the modules of block l. ``rectify=False`` leaves the
    ReEig layers out (``reeig_layers`` is empty): a plain stack of congruences, the control that says
    whether the non-linearity matters.
    """

    def __init__(
        self,
        dims: Sequence[int],
        eps: float = 1e-4,
        *,
        rectify: bool = True,
        dtype: torch.dtype | None = None,
        device=None,
    ):
        super().__init__()
        dims = list(dims)
        if len(dims) < 2 or not all(isinstance(d, int) and d >= 1 for d in dims):
            raise ValueError(f"SPDNet: expected dims as a list of at least 2 positive integers, got {dims!r}")
        if any(b > a for a, b in zip(dims, dims[1:], strict=False)):
            raise ValueError(
                f"SPDNet: dims must not increase (BiMap reduces n_in -> n_out <= n_in), got {dims!r}"
            )
        self.dims = dims
        self.bimap_layers = nn.ModuleList(
            BiMap(a, b, dtype=dtype, device=device) for a, b in zip(dims, dims[1:], strict=False)
        )
        self.reeig_layers = nn.ModuleList(ReEig(eps) for _ in dims[1:]) if rectify else nn.ModuleList()

    def blocks(self) -> list[tuple[BiMap, ReEig | None]]:
        """(BiMap, ReEig) of each block in order; the ReEig is None with ``rectify=False``."""
        reeigs = list(self.reeig_layers) if len(self.reeig_layers) else [None] * len(self.bimap_layers)
        # the ModuleLists hold only what __init__ put there: BiMap and ReEig layers
        return [
            (cast(BiMap, b), cast("ReEig | None", r)) for b, r in zip(self.bimap_layers, reeigs, strict=True)
        ]

    def forward(self, x: Tensor) -> Tensor:
        for bimap, reeig in self.blocks():
            x = bimap(x)
            if reeig is not None:
                x = reeig._forward_symmetric(x)
        return x
