"""Stiefel manifold, StiefelParameter, BiMap, ReEig, LogEig, SPDNet."""

from __future__ import annotations

import copy
import io
import pickle

import numpy as np
import pytest
import torch
from spd_testing import random_symmetric, sample_covariance, with_spectrum

from cov2pose.spd import BiMap, LogEig, ReEig, SPDNet, Stiefel, StiefelParameter, logeig, reeig
from cov2pose.spd._checks import sym

MANIFOLD = Stiefel()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_random_point_is_on_the_manifold(dtype):
    w = MANIFOLD.random(9, 4, dtype=dtype, generator=torch.Generator().manual_seed(0))
    assert w.shape == (9, 4) and w.dtype == dtype
    tol = 1e-6 if dtype == torch.float32 else 1e-14
    assert float(MANIFOLD.distance_to_manifold(w)) < tol


def test_projection_is_tangent_and_idempotent():
    w = MANIFOLD.random(7, 3, dtype=torch.float64)
    g = torch.randn(7, 3, dtype=torch.float64)
    tangent = MANIFOLD.proju(w, g)
    skew_check = w.T @ tangent + tangent.T @ w  # tangent vectors have skew-symmetric W^T V
    torch.testing.assert_close(skew_check, torch.zeros(3, 3, dtype=torch.float64), rtol=0, atol=1e-14)
    torch.testing.assert_close(MANIFOLD.proju(w, tangent), tangent, rtol=0, atol=1e-14)


@pytest.mark.parametrize("float64", [False, True])
@pytest.mark.parametrize("flip", [False, True])
def test_retraction_matches_numpy_qr_with_positive_diagonal(float64, flip):
    w = MANIFOLD.random(6, 3, dtype=torch.float64)
    u = 0.3 * torch.randn(6, 3, dtype=torch.float64)
    if flip:  # w + u close to -w: LAPACK's R has a negative diagonal, the sign fix must turn it
        u = u - 2 * w
    q, r = np.linalg.qr((w + u).numpy())
    expected = q * np.sign(np.diag(r))
    result = MANIFOLD.retr(w, u, float64=float64)
    np.testing.assert_allclose(result.numpy(), expected, rtol=1e-12, atol=1e-12)
    assert (np.diag(result.numpy().T @ (w + u).numpy()) > 0).all()  # diag(R) = diag(Q^T A) > 0


def test_stiefel_parameter_survives_copy_pickle_save_and_dtype_change():
    module = torch.nn.Module()
    module.weight = StiefelParameter(MANIFOLD.random(5, 2))
    assert isinstance(module.weight.manifold, Stiefel)
    for clone in (
        copy.deepcopy(module.weight),
        pickle.loads(pickle.dumps(module.weight)),
    ):
        assert isinstance(clone, StiefelParameter) and torch.equal(clone, module.weight)
    buffer = io.BytesIO()
    torch.save(module.weight, buffer)
    buffer.seek(0)
    assert isinstance(torch.load(buffer, weights_only=False), StiefelParameter)
    module.double()
    assert isinstance(module.weight, StiefelParameter) and module.weight.dtype == torch.float64
    with pytest.raises(ValueError, match=r"\(\.\.\., n, p\) with n >= p"):
        StiefelParameter(torch.zeros(2, 3))


def test_bimap_initialises_on_stiefel_and_computes_congruence():
    torch.manual_seed(0)
    layer = BiMap(8, 3).double()
    assert isinstance(layer.weight, StiefelParameter) and layer.weight.shape == (8, 3)
    assert float(MANIFOLD.distance_to_manifold(layer.weight.detach())) < 1e-6
    x = torch.stack([sample_covariance(8, samples=12, seed=s) for s in range(2)])
    w = layer.weight.detach()
    torch.testing.assert_close(layer(x), w.T @ x @ w, rtol=1e-12, atol=1e-12)
    torch.manual_seed(0)
    assert not torch.equal(BiMap(8, 3).weight, BiMap(8, 3).weight)  # fresh draws differ
    torch.manual_seed(1)
    first = BiMap(8, 3).weight.detach().clone()
    torch.manual_seed(1)
    assert torch.equal(first, BiMap(8, 3).weight.detach())  # but follow torch.manual_seed


def test_bimap_gradients_match_gradcheck():
    layer = BiMap(6, 4).double()
    x = sample_covariance(6, samples=4, seed=1).expand(2, 6, 6).clone().requires_grad_(True)
    w = layer.weight.detach().clone().requires_grad_(True)
    from cov2pose.spd.layers import _Congruence

    assert torch.autograd.gradcheck(lambda a, b: _Congruence.apply(sym(a), b), (x, w))


@pytest.mark.parametrize("n_in, n_out", [(3, 5), (0, 0), (4, 0)])
def test_bimap_rejects_bad_sizes(n_in, n_out):
    with pytest.raises(ValueError, match="n_out <= n_in"):
        BiMap(n_in, n_out)


def test_bimap_rejects_wrong_input_shape():
    with pytest.raises(ValueError, match=r"\(\.\.\., 6, 6\)"):
        BiMap(6, 2)(torch.zeros(2, 5, 5))


def test_reeig_module_records_lifted_fraction():
    layer = ReEig(1e-4).double()
    layer(with_spectrum([1.0, 2.0, 3.0, 4.0], seed=0))
    assert layer.last_lifted_fraction == 0.0
    layer(sample_covariance(4, samples=2, seed=1))  # rank 1: three eigenvalues lifted
    assert isinstance(layer.last_lifted_fraction, float) and layer.last_lifted_fraction == pytest.approx(0.75)


def test_logeig_module_is_logeig():
    x = with_spectrum([0.5, 1.0, 4.0], seed=2)
    torch.testing.assert_close(LogEig()(x), logeig(x))


def test_spdnet_structure_and_forward():
    torch.manual_seed(0)
    net = SPDNet([10, 6, 4], eps=1e-3).double()
    assert [type(m) for m in net.reeig_layers] == [ReEig, ReEig]
    assert [(b.n_in, b.n_out) for b in net.bimap_layers] == [(10, 6), (6, 4)]
    x = sample_covariance(10, samples=4, seed=3).expand(3, 10, 10)
    expected = x
    for bimap in net.bimap_layers:
        w = bimap.weight.detach()
        expected = reeig(w.T @ expected @ w, 1e-3, use_shortcut=False)
    torch.testing.assert_close(net(x), expected, rtol=1e-10, atol=1e-12)
    lifted = [layer.last_lifted_fraction for layer in net.reeig_layers]
    assert all(isinstance(f, float) for f in lifted)
    assert lifted[0] > 0  # rank 3 input reduced to 6 x 6: three eigenvalues lifted


def test_spdnet_without_rectification_is_the_chain_of_congruences():
    torch.manual_seed(0)
    net = SPDNet([10, 6, 4], eps=1e-3, rectify=False).double()
    assert len(net.reeig_layers) == 0
    x = sample_covariance(10, samples=4, seed=3).expand(2, 10, 10)  # rank 3: ReEig would lift
    w1, w2 = (b.weight.detach() for b in net.bimap_layers)
    torch.testing.assert_close(net(x), w2.T @ (w1.T @ x @ w1) @ w2, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("dims", [[4], [4, 5], [4, 0], [4.0, 2]])
def test_spdnet_rejects_bad_dims(dims):
    with pytest.raises(ValueError, match="dims"):
        SPDNet(dims)


def test_spdnet_backward_is_finite_on_identity_where_plain_is_not():
    torch.manual_seed(0)
    net = SPDNet([6, 4, 3]).double()
    x = torch.eye(6, dtype=torch.float64).expand(2, 6, 6).clone().requires_grad_(True)
    (net(x) * random_symmetric(3, seed=4)).sum().backward()
    assert torch.isfinite(x.grad).all()
    assert all(torch.isfinite(b.weight.grad).all() for b in net.bimap_layers)


def test_reeig_skips_the_cholesky_only_while_it_cannot_help(monkeypatch):
    calls = []
    real = torch.linalg.cholesky_ex

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(torch.linalg, "cholesky_ex", counting)
    deficient = torch.stack([sample_covariance(5, samples=3, seed=s) for s in range(2)])
    full = torch.stack([with_spectrum([1.0, 2.0, 3.0, 4.0, 5.0], seed=s) for s in range(2)])
    layer = ReEig(1e-4)
    seen = []
    for x in (deficient, deficient, full, full):
        y = layer(x)
        torch.testing.assert_close(y, reeig(x, 1e-4, use_shortcut=False), rtol=1e-12, atol=1e-12)
        seen.append(len(calls))
    # tried on the first batch, skipped on the second (the first showed it useless), skipped on the third
    # (decided by the second), which shows it would help: tried again on the fourth.
    assert seen == [1, 1, 1, 2]
    assert layer.last_lifted_fraction == 0.0
    always = ReEig(1e-4, adaptive_shortcut=False)
    before = len(calls)
    always(deficient)
    always(deficient)
    assert len(calls) - before == 2


def test_bimap_rejects_non_symmetric_input_and_symmetrises_rounding():
    layer = BiMap(5, 3).double()
    x = sample_covariance(5, samples=9, seed=5)
    with pytest.raises(ValueError, match="symmetric"):
        layer(x + 1e-3 * torch.triu(torch.ones(5, 5, dtype=torch.float64), diagonal=1))
    with pytest.raises(ValueError, match="NaN or Inf"):
        layer(torch.full((5, 5), float("nan"), dtype=torch.float64))
    nudged = x.clone()
    nudged[0, 1] += 1e-13
    w = layer.weight.detach()
    torch.testing.assert_close(layer(nudged), w.T @ sym(nudged) @ w, rtol=1e-12, atol=1e-12)
