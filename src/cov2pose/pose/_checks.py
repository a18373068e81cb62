"""Input validation shared by the pose modules: bad shapes fail loudly with the expected shape named."""

from __future__ import annotations

import torch

from cov2pose.spd._checks import check_spd_dtype


def check_tensor(x: object, name: str) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    return x


def check_trailing_shape(x: object, trailing: tuple[int, ...], name: str) -> torch.Tensor:
    """Require ``x.shape[-len(trailing):] == trailing`` (any leading batch dims allowed)."""
    x = check_tensor(x, name)
    expected = "(..., " + ", ".join(str(d) for d in trailing) + ")"
    if x.ndim < len(trailing) or tuple(x.shape[-len(trailing) :]) != trailing:
        raise ValueError(f"{name}: expected shape {expected}, got {tuple(x.shape)}")
    if not (x.is_floating_point()):
        raise ValueError(f"{name}: expected a floating point tensor of shape {expected}, got dtype {x.dtype}")
    return x


def check_finite(x: torch.Tensor, name: str, hint: str = "") -> None:
    if not bool(torch.isfinite(x).all()):
        count = int((~torch.isfinite(x)).sum())
        raise ValueError(f"{name}: contains NaN or Inf ({count} entries){hint}")


# Translations enter the codecs through exp (or sit next to exp'd angles), so raw millimetres overflow.
ENCODE_OVERFLOW_HINT = "; t must be normalised (TranslationNormalizer) and finite before encoding"

# Relative asymmetry |S - S^T| / |S| tolerated before a decoder refuses the input: generous enough for
# float32 round-off from BiMap / eigen-reconstruction layers, strict enough to reject a non-symmetric matrix.
_SYMMETRY_RTOL = 1e-3


def _describe_indices(mask: torch.Tensor, limit: int = 10) -> str:
    """Human-readable list of the batch indices where ``mask`` is True."""
    if mask.ndim == 0:
        return "[the unbatched matrix]"
    rows = mask.nonzero().tolist()
    idx = [row[0] if len(row) == 1 else tuple(row) for row in rows]
    shown = ", ".join(str(i) for i in idx[:limit])
    more = f" and {len(idx) - limit} more" if len(idx) > limit else ""
    return f"[{shown}{more}]"


def checked_cholesky(S: object, n: int, name: str) -> torch.Tensor:
    """Differentiable lower Cholesky factor of a batch of SPD (..., n, n) matrices, or a ValueError.

    The error names the batch elements that are non-finite, non-symmetric or not positive definite, so a
    bad network output never turns silently into NaN poses.
    """
    S = check_trailing_shape(S, (n, n), name)
    check_spd_dtype(S, name)
    finite = torch.isfinite(S).flatten(-2).all(-1)
    if not bool(finite.all()):
        raise ValueError(f"{name}: batch elements {_describe_indices(~finite)} contain NaN or Inf")
    St = S.transpose(-1, -2)
    scale = torch.linalg.matrix_norm(S).clamp_min(1e-30)
    asym = torch.linalg.matrix_norm(S - St) > _SYMMETRY_RTOL * scale
    if bool(asym.any()):
        raise ValueError(
            f"{name}: batch elements {_describe_indices(asym)} are not symmetric; "
            f"expected SPD (..., {n}, {n})"
        )
    # Symmetrising makes the gradient w.r.t. S symmetric (Cholesky alone only reads the lower triangle).
    L, info = torch.linalg.cholesky_ex((S + St) / 2)
    not_pd = info != 0
    if bool(not_pd.any()):
        raise ValueError(
            f"{name}: batch elements {_describe_indices(not_pd)} are not positive definite "
            f"(Cholesky failed); expected SPD (..., {n}, {n})"
        )
    return L
