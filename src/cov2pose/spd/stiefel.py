"""The Stiefel manifold St(n, p) = {W in R^(n x p) : W^T W = I_p} and a parameter that lives on it."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from cov2pose.spd._checks import sym

__all__ = ["Stiefel", "StiefelParameter"]


class Stiefel:
    """Column-orthonormal matrices (..., n, p), n >= p, with the embedded (Euclidean) metric.

    Stateless; one instance serves every parameter.
    """

    def proju(self, w: Tensor, g: Tensor) -> Tensor:
        """Tangent projection at w of an ambient gradient g: g - w sym(w^T g), shapes (..., n, p)."""
        return g - w @ sym(w.mT @ g)

    def retr(self, w: Tensor, u: Tensor, *, float64: bool = False) -> Tensor:
        """QR retraction: the Q factor of w + u (..., n, p), its columns signed so that diag(R) > 0.

        With ``float64`` the QR runs in double precision and the result is cast back to w's dtype.
        """
        target = w + u
        q, r = torch.linalg.qr(target.double() if float64 else target, mode="reduced")
        # sign(0) would zero a column; a zero diagonal entry can take either sign, so count it as positive.
        signs = torch.where(r.diagonal(dim1=-2, dim2=-1) < 0, -1.0, 1.0).to(q.dtype)
        return (q * signs.unsqueeze(-2)).to(w.dtype)

    def random(
        self, n: int, p: int, *, dtype: torch.dtype | None = None, device=None, generator=None
    ) -> Tensor:
        """A Haar-random point (n, p): the sign-fixed Q factor of a Gaussian matrix."""
        if not (isinstance(n, int) and isinstance(p, int)) or p < 1 or p > n:
            raise ValueError(
                f"Stiefel: expected integers n >= p >= 1 for an (n, p) point, got n={n!r}, p={p!r}"
            )
        gaussian = torch.randn(n, p, dtype=torch.float64, device=device, generator=generator)
        point = self.retr(torch.zeros_like(gaussian), gaussian)
        return point.to(dtype or torch.get_default_dtype()).contiguous()  # LAPACK's Q is column-major

    def distance_to_manifold(self, w: Tensor) -> Tensor:
        """max |W^T W - I| per matrix (...): 0 on the manifold."""
        eye = torch.eye(w.shape[-1], dtype=w.dtype, device=w.device)
        return (w.mT @ w - eye).abs().amax(dim=(-2, -1))

    def __repr__(self) -> str:
        return "Stiefel()"


def _rebuild_stiefel_parameter(data: Tensor, requires_grad: bool) -> StiefelParameter:
    return StiefelParameter(data, requires_grad=requires_grad)


class StiefelParameter(nn.Parameter):
    """An ``nn.Parameter`` of shape (..., n, p) constrained to the Stiefel manifold; ``.manifold`` says so.

    ``MixedOptimizer`` steps these by the Riemannian update (projection, step, QR retraction) and every other
    parameter by Adam. Survives ``copy.deepcopy``, pickling and ``module.to(...)`` as a StiefelParameter.
    """

    manifold = Stiefel()

    def __new__(cls, data: Tensor | None = None, requires_grad: bool = True):
        if data is not None and (data.ndim < 2 or data.shape[-2] < data.shape[-1]):
            raise ValueError(
                f"StiefelParameter: expected shape (..., n, p) with n >= p, got {tuple(data.shape)}"
            )
        return super().__new__(cls, data, requires_grad)

    def __reduce_ex__(self, protocol):
        return _rebuild_stiefel_parameter, (self.data, self.requires_grad)

    # torch types Tensor.__repr__ through a decorator that leaves a nameless keyword: no override matches it
    def __repr__(self) -> str:  # type: ignore[override]
        return "StiefelParameter containing:\n" + repr(self.data)
