"""The SPD layers against spd-learn (BSD-3, a second implementation): BiMap, ReEig, LogEig and ExpEig,
forward values and gradients, on spectra away from eigenvalue ties (where both are exact)."""

from __future__ import annotations

import pytest
import torch
from spd_learn import modules as reference
from spd_learn.functional import bimap_transform
from spd_testing import random_symmetric, with_spectrum

from cov2pose.spd import BiMap, LogEig, ReEig, expeig

# distinct, well-separated eigenvalues: 0.003 and 0.04 lie below ReEig's eps = 0.05, the rest above
SPECTRA = [[0.003, 0.04, 0.3, 0.9, 1.7, 3.2], [0.01, 0.2, 0.45, 0.8, 2.5, 6.0]]


def _batch(dtype=torch.float64):
    return torch.stack([with_spectrum(values, seed=i, dtype=dtype) for i, values in enumerate(SPECTRA)])


def _value_and_gradient(layer, x, upstream):
    """layer(x) and d<upstream, layer(x)>/dx for a symmetric upstream gradient (one convention for both)."""
    x = x.clone().requires_grad_(True)
    y = layer(x)
    (grad,) = torch.autograd.grad((y * upstream).sum(), x)
    return y.detach(), grad


def _assert_same(ours, theirs, x, tol):
    upstream = random_symmetric(x.shape[-1], seed=7, batch=x.shape[:-2])
    y, grad = _value_and_gradient(ours, x, upstream)
    y_ref, grad_ref = _value_and_gradient(theirs, x, upstream)
    torch.testing.assert_close(y, y_ref, rtol=tol, atol=tol)
    torch.testing.assert_close(grad, grad_ref, rtol=tol, atol=tol)
    assert float(grad.abs().max()) > 1e-3  # a gradient that says something


@pytest.mark.parametrize(
    ("ours", "theirs"),
    [
        (ReEig(eps=0.05), reference.ReEig(threshold=0.05, dtype=torch.float64)),  # eps not rounded to f32
        (LogEig(), reference.LogEig(upper=False, flatten=False)),
        (expeig, reference.ExpEig(upper=False, flatten=False)),
    ],
    ids=["reeig", "logeig", "expeig"],
)
def test_eigenvalue_layers_equal_spd_learns(ours, theirs):
    _assert_same(ours, theirs, _batch(), tol=1e-10)


def test_reeig_lifts_what_spd_learn_lifts_in_float32():
    x = _batch(torch.float32)
    _assert_same(ReEig(eps=0.05), reference.ReEig(threshold=0.05), x, tol=2e-5)


def test_bimap_equals_spd_learns_congruence_and_its_autograd():
    torch.manual_seed(0)
    layer = BiMap(6, 3, dtype=torch.float64)
    x = _batch().requires_grad_(True)
    weight = layer.weight.detach().clone().requires_grad_(True)
    upstream = random_symmetric(3, seed=8, batch=(2,))
    y = layer(x)
    y_ref = bimap_transform(x, weight)
    torch.testing.assert_close(y, y_ref, rtol=1e-12, atol=1e-12)
    grad_x, grad_w = torch.autograd.grad((y * upstream).sum(), (x, layer.weight))
    ref_x, ref_w = torch.autograd.grad((y_ref * upstream).sum(), (x, weight))
    torch.testing.assert_close(grad_x, ref_x, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(grad_w, ref_w, rtol=1e-12, atol=1e-12)
