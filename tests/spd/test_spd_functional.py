"""cov2pose.spd.functional against independent truth: scipy, finite differences, gradcheck."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.linalg
import torch
from spd_testing import (
    directional_check,
    plain_reeig,
    random_symmetric,
    sample_covariance,
    with_spectrum,
)

from cov2pose.spd import ReEig, expeig, invsqrtm, logeig, reeig, sqrtm
from cov2pose.spd._checks import sym

EPS = 1e-4

# Spectra for ReEig with eps = 1e-4; every eigenvalue keeps >= 3e-5 from the kink, so finite differences never
# cross it. Eigenvalues 8e-5 apart on both sides of eps make the third derivative ~1e8: steps of 1e-8 keep the
# central difference's truncation error (~ h^2 f''') near 1e-8.
REEIG_CASES = {
    "identity": torch.eye(6, dtype=torch.float64),
    "identity below eps": 1e-5 * torch.eye(6, dtype=torch.float64),
    "rank-deficient covariance": sample_covariance(7, samples=4, seed=3),
    "near-degenerate (gaps 1e-9)": with_spectrum(
        [1e-5, 1e-5 + 1e-9, 0.3, 0.3 + 1e-9, 0.3 + 2e-9, 2.0], seed=4
    ),
    "both sides of eps": with_spectrum([2e-5, 5e-5, 7e-5, 1.5e-4, 3e-4, 1.0], seed=5),
    "repeated on both sides": with_spectrum([5e-5, 5e-5, 5e-5, 0.5, 0.5, 0.5], seed=6),
    "well-conditioned": with_spectrum([0.5, 0.8, 1.1, 1.7, 2.3, 3.0], seed=7),
}

SPD_CASES = {
    "identity": torch.eye(5, dtype=torch.float64),
    "near-degenerate (gaps 1e-9)": with_spectrum([1.0, 1.0 + 1e-9, 1.0 + 2e-9, 2.0, 5.0], seed=8),
    "lifted rank-deficient covariance": sample_covariance(6, samples=3, seed=9)
    + 1e-2 * torch.eye(6, dtype=torch.float64),
    "well-conditioned": with_spectrum([0.4, 0.9, 1.3, 2.0, 3.5], seed=10),
}

SPD_FUNCTIONS = {"logeig": logeig, "expeig": expeig, "sqrtm": sqrtm, "invsqrtm": invsqrtm}


def reeig_eig_path(x):
    return reeig(x, EPS, use_shortcut=False)


def reeig_default(x):
    return reeig(x, EPS)


REEIG_VARIANTS = {"shortcut": reeig_default, "eig path": reeig_eig_path}


@dataclass(frozen=True)
class GradientCase:
    """A function, a point and the finite-difference step and tolerances its derivatives are checked with."""

    fn: Callable[[torch.Tensor], torch.Tensor]
    x: torch.Tensor
    step: float
    fd_tol: float
    gradcheck_atol: float


# exp of eigenvalues near 6 amplifies rounding: a larger step for expeig (its third derivative is mild)
GRADIENT_CASES = {
    **{
        f"reeig {variant}, {case}": GradientCase(fn, x, 1e-8, 1e-7, 1e-6)
        for variant, fn in REEIG_VARIANTS.items()
        for case, x in REEIG_CASES.items()
    },
    **{
        f"{name}, {case}": GradientCase(fn, x, 1e-5 if name == "expeig" else 1e-7, 1e-6, 1e-5)
        for name, fn in SPD_FUNCTIONS.items()
        for case, x in SPD_CASES.items()
    },
}


@pytest.mark.parametrize("name", list(GRADIENT_CASES))
def test_gradient_matches_finite_differences(name):
    case = GRADIENT_CASES[name]
    analytic, numeric = directional_check(case.fn, case.x, step=case.step)
    assert np.isfinite(analytic)
    assert abs(analytic - numeric) <= case.fd_tol + 1e-6 * abs(numeric)


@pytest.mark.parametrize("name", list(GRADIENT_CASES))
def test_gradcheck(name):
    case = GRADIENT_CASES[name]
    x = case.x.clone().requires_grad_(True)
    fn = case.fn
    assert torch.autograd.gradcheck(
        lambda a: fn(sym(a)), (x,), eps=case.step, atol=case.gradcheck_atol, rtol=1e-5
    )


def test_expeig_gradcheck_on_indefinite_input():
    x = with_spectrum([-2.0, -0.5, -0.5, 0.0, 1.5], seed=11).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a: expeig(sym(a)), (x,), atol=1e-7, rtol=1e-6)


SCIPY_REFERENCES = {
    "logeig": scipy.linalg.logm,
    "expeig": scipy.linalg.expm,
    "sqrtm": scipy.linalg.sqrtm,
    "invsqrtm": lambda a: np.linalg.inv(scipy.linalg.sqrtm(a)),
}


@pytest.mark.parametrize("name", list(SPD_FUNCTIONS))
@pytest.mark.parametrize("case", list(SPD_CASES))
def test_spd_functions_match_scipy(name, case):
    x = SPD_CASES[case]
    expected = np.real(SCIPY_REFERENCES[name](x.numpy()))
    np.testing.assert_allclose(SPD_FUNCTIONS[name](x).numpy(), expected, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("case", list(REEIG_CASES))
def test_reeig_forward_lifts_exactly_the_small_eigenvalues(case):
    x = REEIG_CASES[case]
    values, vectors = np.linalg.eigh(x.numpy())
    expected = (vectors * np.maximum(values, EPS)) @ vectors.T
    for variant in REEIG_VARIANTS.values():
        np.testing.assert_allclose(variant(x).numpy(), expected, rtol=1e-10, atol=1e-13)


def test_reeig_shortcut_is_identity_when_all_eigenvalues_exceed_eps():
    x = with_spectrum([2e-4, 1.0, 2.0, 3.0], seed=12)
    layer = ReEig(EPS)
    y = layer(x)
    assert torch.equal(y, x)
    assert layer.last_lifted_fraction == 0.0
    xr = x.clone().requires_grad_(True)
    g = random_symmetric(4, seed=13)
    (grad,) = torch.autograd.grad((reeig(xr, EPS) * g).sum(), xr)
    torch.testing.assert_close(grad, g, rtol=0, atol=0)


def test_plain_autograd_is_nan_at_identity_where_ours_is_finite():
    g = random_symmetric(5, seed=14)
    x = torch.eye(5, dtype=torch.float64, requires_grad=True)
    (plain_grad,) = torch.autograd.grad((plain_reeig(x, EPS) * g).sum(), x)
    assert not torch.isfinite(plain_grad).all()
    for variant in REEIG_VARIANTS.values():
        (grad,) = torch.autograd.grad((variant(x) * g).sum(), x)
        torch.testing.assert_close(grad, g)  # ReEig is the identity around I
    (log_grad,) = torch.autograd.grad((logeig(x) * g).sum(), x)
    torch.testing.assert_close(log_grad, g)  # d log at I is the identity map


def test_lifted_fraction_counts_eigenvalues_below_eps():
    deficient = sample_covariance(6, samples=3, seed=15)  # rank 2: four eigenvalues are 0
    x = torch.stack([deficient, with_spectrum([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], seed=16)])
    expected = float((torch.linalg.eigvalsh(x) < EPS).sum()) / x[..., 0].numel()
    assert expected == pytest.approx(4 / 12)
    layer = ReEig(EPS)
    layer(x)  # the Cholesky shortcut passes the full-rank matrix, the eigendecomposition counts the other
    assert layer.last_lifted_fraction == pytest.approx(expected)
    layer(deficient)  # every matrix rank-deficient: the next batch skips the shortcut
    layer(x)  # ... and counts both matrices by eigendecomposition
    assert layer.last_lifted_fraction == pytest.approx(expected)


def test_shortcut_and_eig_path_agree_on_a_mixed_batch():
    x = torch.stack(
        [sample_covariance(6, samples=3, seed=17), with_spectrum([1.0, 1.0, 2.0, 2.0, 3.0, 3.0], seed=18)]
    ).reshape(2, 1, 6, 6)
    g = random_symmetric(6, seed=19, batch=(2, 1))
    results = []
    for use_shortcut in (True, False):
        xr = x.clone().requires_grad_(True)
        y = reeig(xr, EPS, use_shortcut=use_shortcut)
        (grad,) = torch.autograd.grad((y * g).sum(), xr)
        results.append((y.detach(), grad))
    torch.testing.assert_close(results[0][0], results[1][0], rtol=1e-12, atol=1e-13)
    torch.testing.assert_close(results[0][1], results[1][1], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["reeig", *SPD_FUNCTIONS])
def test_arbitrary_batch_dims_match_per_matrix_results(name):
    fn = reeig if name == "reeig" else SPD_FUNCTIONS[name]
    x = torch.stack([sample_covariance(5, samples=8, seed=s) + 0.1 * torch.eye(5) for s in range(6)])
    x = x.reshape(2, 3, 5, 5)
    batched = fn(x)
    for i in range(2):
        for j in range(3):
            torch.testing.assert_close(batched[i, j], fn(x[i, j]), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["reeig", *SPD_FUNCTIONS])
def test_float32_agrees_with_float64(name):
    fn = reeig if name == "reeig" else SPD_FUNCTIONS[name]
    x64 = sample_covariance(8, samples=5, seed=20) + (0.2 if name != "reeig" else 0.0) * torch.eye(8)
    g64 = random_symmetric(8, seed=21)
    grads = {}
    for dtype in (torch.float32, torch.float64):
        x = x64.to(dtype).requires_grad_(True)
        y = fn(x)
        assert y.dtype == dtype
        (grads[dtype],) = torch.autograd.grad((y * g64.to(dtype)).sum(), x)
    torch.testing.assert_close(grads[torch.float32].double(), grads[torch.float64], rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("fn", [reeig, logeig, expeig, sqrtm, invsqrtm])
@pytest.mark.parametrize(
    "bad, message",
    [
        (torch.ones(4, dtype=torch.float64), r"\(\.\.\., n, n\)"),
        (torch.ones(2, 3, 4, dtype=torch.float64), r"\(\.\.\., n, n\)"),
        (torch.tensor([[1.0, 2.0], [0.0, 1.0]], dtype=torch.float64), "symmetric"),
        (torch.tensor([[1.0, float("nan")], [float("nan"), 1.0]]), "NaN or Inf"),
        (torch.tensor([[float("inf"), 0.0], [0.0, 1.0]]), "NaN or Inf"),
        (torch.eye(3, dtype=torch.int64), "floating-point"),
    ],
)
def test_bad_input_raises_value_error_with_expected_shape(fn, bad, message):
    with pytest.raises(ValueError, match=message):
        fn(bad)


def test_tiny_asymmetry_is_tolerated_and_symmetrised():
    x = with_spectrum([0.5, 1.0, 2.0], seed=22)
    noisy = x + 1e-12 * torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    y = logeig(noisy)
    torch.testing.assert_close(y, y.mT, rtol=0, atol=1e-15)
    torch.testing.assert_close(y, logeig(x), rtol=1e-10, atol=1e-11)


@pytest.mark.parametrize("fn", [logeig, sqrtm, invsqrtm])
def test_non_positive_definite_input_is_rejected(fn):
    with pytest.raises(ValueError, match="positive definite"):
        fn(with_spectrum([-1e-3, 1.0, 2.0], seed=23))


@pytest.mark.parametrize("eps", [0.0, -1e-4, float("nan"), float("inf"), True])
def test_reeig_rejects_bad_eps(eps):
    with pytest.raises(ValueError, match="eps"):
        reeig(torch.eye(3), eps)


def test_reeig_result_does_not_alias_its_input():
    x = with_spectrum([1.0, 2.0, 3.0], seed=24)
    y = reeig(x, EPS)
    y.add_(1.0)
    torch.testing.assert_close(x, with_spectrum([1.0, 2.0, 3.0], seed=24), rtol=0, atol=0)


@pytest.mark.parametrize(("dtype", "largest"), [(torch.float32, 88.8), (torch.float64, 709.8)])
def test_expeig_refuses_an_exponential_that_overflows(dtype, largest):
    below = torch.diag(torch.tensor([largest - 0.2, 1.0], dtype=dtype))
    assert torch.isfinite(expeig(below)).all()
    with pytest.raises(ValueError, match=r"expeig: the largest eigenvalue .* overflows to inf"):
        expeig(torch.diag(torch.tensor([largest, 1.0], dtype=dtype)))


@pytest.mark.parametrize(("dtype", "low"), [(torch.float32, -100.0), (torch.float64, -745.0)])
def test_expeig_gradient_is_finite_where_the_small_exponential_underflows(dtype, low):
    # diagonal X, all-ones upstream gradient: the gradient is the Loewner matrix of exp itself,
    # F_ii = e^l_i and F_ij = (e^l_i - e^l_j) / (l_i - l_j); e^low is subnormal or 0 in the dtype
    values = [low, 0.0, 1.5]
    x = torch.diag(torch.tensor(values, dtype=dtype)).requires_grad_(True)
    (grad,) = torch.autograd.grad(expeig(x).sum(), x)
    expected = [
        [math.exp(a) if a == b else (math.exp(a) - math.exp(b)) / (a - b) for b in values] for a in values
    ]
    torch.testing.assert_close(grad, torch.tensor(expected, dtype=dtype), rtol=1e-6, atol=0)
