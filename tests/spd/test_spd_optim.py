"""MixedOptimizer: the closed-form Riemannian step, Adam equivalence, schedulers, state_dict."""

from __future__ import annotations

import copy
import io

import geoopt  # dev extra: the reference Stiefel manifold
import numpy as np
import pytest
import torch
from torch import nn

from cov2pose.spd import MixedOptimizer, SPDNet, Stiefel, StiefelParameter


class TinyModel(nn.Module):
    def __init__(self, dtype=torch.float64):
        super().__init__()
        self.spd = SPDNet([6, 4, 3], dtype=dtype)
        self.head = nn.Linear(9, 2, dtype=dtype)

    def forward(self, x):
        return self.head(self.spd(x).flatten(-2))


def set_random_grads(params, seed):
    generator = torch.Generator().manual_seed(seed)
    for p in params:
        p.grad = torch.randn(p.shape, generator=generator, dtype=torch.float64).to(p.dtype)


def closed_form_stiefel_step(w: np.ndarray, g: np.ndarray, lr: float) -> np.ndarray:
    """Supplementary A, written out independently with numpy."""
    wtg = w.T @ g
    tangent = g - w @ (0.5 * (wtg + wtg.T))
    q, r = np.linalg.qr(w - lr * tangent)
    return q * np.sign(np.diag(r))


def test_groups_are_split_by_parameter_kind():
    torch.manual_seed(0)
    model = TinyModel()
    opt = MixedOptimizer(model.parameters(), lr=1e-3, stiefel_lr=0.05)
    kinds = [(g["stiefel"], g["lr"], len(g["params"])) for g in opt.param_groups]
    assert kinds == [(False, 1e-3, 2), (True, 0.05, 2)]
    assert all(isinstance(p, StiefelParameter) for p in opt.param_groups[1]["params"])


def test_one_stiefel_step_equals_closed_form():
    torch.manual_seed(0)
    w0 = Stiefel().random(7, 3, dtype=torch.float64)
    param = StiefelParameter(w0.clone())
    opt = MixedOptimizer([param], stiefel_lr=0.1)
    g = torch.randn(7, 3, dtype=torch.float64)
    param.grad = g.clone()
    opt.step()
    expected = closed_form_stiefel_step(w0.numpy(), g.numpy(), 0.1)
    np.testing.assert_allclose(param.detach().numpy(), expected, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("qr_float64", [True, False])
def test_float32_weights_stay_orthonormal_over_many_steps(qr_float64):
    torch.manual_seed(0)
    param = StiefelParameter(Stiefel().random(40, 10, dtype=torch.float32))
    opt = MixedOptimizer([param], stiefel_lr=0.2, qr_float64=qr_float64)
    for step in range(300):
        set_random_grads([param], seed=step)
        opt.step()
    assert param.dtype == torch.float32
    assert float(Stiefel().distance_to_manifold(param.detach())) < 2e-6


@pytest.mark.parametrize("weight_decay", [0.0, 0.01])
def test_euclidean_part_equals_torch_adam(weight_decay):
    torch.manual_seed(0)
    model = TinyModel()
    reference = copy.deepcopy(model)
    ours = MixedOptimizer(model.parameters(), lr=1e-2, betas=(0.8, 0.99), weight_decay=weight_decay)
    adam = torch.optim.Adam(
        reference.head.parameters(), lr=1e-2, betas=(0.8, 0.99), weight_decay=weight_decay
    )
    for step in range(5):
        set_random_grads(model.parameters(), seed=step)
        set_random_grads(reference.parameters(), seed=step)
        ours.step()
        adam.step()
    for mine, theirs in zip(model.head.parameters(), reference.head.parameters(), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=0, atol=0)  # the same Adam, bit for bit
    assert not torch.equal(model.head.weight, TinyModel().head.weight)


def test_reduce_lr_on_plateau_lowers_both_groups():
    model = TinyModel()
    opt = MixedOptimizer(model.parameters(), lr=1e-4, stiefel_lr=1e-2)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=1)
    for loss in (1.0, 1.0, 1.0):
        scheduler.step(loss)
    assert [g["lr"] for g in opt.param_groups] == pytest.approx([0.5e-4, 0.5e-2])


def test_step_lr_scales_both_groups():
    model = TinyModel()
    opt = MixedOptimizer(model.parameters(), lr=1e-4, stiefel_lr=1e-2)
    scheduler = torch.optim.lr_scheduler.StepLR(opt, step_size=1, gamma=0.1)
    set_random_grads(model.parameters(), seed=0)
    opt.step()
    scheduler.step()
    assert [g["lr"] for g in opt.param_groups] == pytest.approx([1e-5, 1e-3])


def test_state_dict_round_trip_continues_identically():
    torch.manual_seed(0)
    model = TinyModel()
    opt = MixedOptimizer(model.parameters(), lr=1e-2, stiefel_lr=0.05)
    for step in range(3):
        set_random_grads(model.parameters(), seed=step)
        opt.step()
    buffer = io.BytesIO()
    torch.save({"model": model.state_dict(), "opt": opt.state_dict()}, buffer)
    buffer.seek(0)
    saved = torch.load(buffer)

    restored = TinyModel()
    restored.load_state_dict(saved["model"])
    restored_opt = MixedOptimizer(restored.parameters(), lr=1.0, stiefel_lr=1.0)
    restored_opt.load_state_dict(saved["opt"])
    assert [g["lr"] for g in restored_opt.param_groups] == [1e-2, 0.05]

    for m, o in ((model, opt), (restored, restored_opt)):
        set_random_grads(m.parameters(), seed=99)
        o.step()
    for a, b in zip(model.parameters(), restored.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_a_deep_copy_steps_like_the_original():
    torch.manual_seed(0)
    model = TinyModel()
    opt = MixedOptimizer(model.parameters(), lr=1e-2, stiefel_lr=0.05)
    set_random_grads(model.parameters(), seed=0)
    opt.step()
    twin_model, twin_opt = copy.deepcopy((model, opt))
    for m, o in ((model, opt), (twin_model, twin_opt)):
        set_random_grads(m.parameters(), seed=1)
        o.step()
    for a, b in zip(model.parameters(), twin_model.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert twin_opt.state[twin_model.head.weight]["step"] == 2


def step_beside_geoopt(method: str, reference_class, lr: float, steps: int):
    """Our Stiefel step and geoopt's optimizer from one start with the same gradients, ``steps`` times."""
    torch.manual_seed(0)
    w0 = Stiefel().random(9, 4, dtype=torch.float64)
    ours = StiefelParameter(w0.clone())
    theirs = geoopt.ManifoldParameter(w0.clone(), manifold=geoopt.EuclideanStiefel())
    mine = MixedOptimizer([ours], stiefel_lr=lr, qr_float64=False, stiefel_method=method)
    reference = reference_class([theirs], lr=lr)
    for step in range(steps):
        set_random_grads([ours, theirs], seed=step)
        theirs.grad.copy_(ours.grad)
        mine.step()
        reference.step()
    return w0, (ours, mine), (theirs, reference)


def test_stiefel_step_equals_geoopts_riemannian_sgd():
    # RiemannianSGD without momentum: retr(w, -lr proju(w, g))
    w0, (ours, _), (theirs, _) = step_beside_geoopt("sgd", geoopt.optim.RiemannianSGD, lr=0.3, steps=5)
    torch.testing.assert_close(ours.detach(), theirs.detach(), rtol=0, atol=1e-13)
    assert float((ours.detach() - w0).abs().max()) > 0.1


def test_stiefel_adam_equals_geoopts_riemannian_adam():
    # RiemannianAdam's defaults are ours: betas (0.9, 0.999), eps 1e-8
    w0, (ours, mine), (theirs, reference) = step_beside_geoopt(
        "adam", geoopt.optim.RiemannianAdam, lr=0.05, steps=6
    )
    torch.testing.assert_close(ours.detach(), theirs.detach(), rtol=0, atol=1e-12)
    torch.testing.assert_close(
        mine.state[ours]["exp_avg"], reference.state[theirs]["exp_avg"], rtol=0, atol=1e-12
    )
    assert float((ours.detach() - w0).norm()) > 0.05


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_stiefel_adam_step_length_does_not_follow_the_gradient_scale(scale):
    """A Riemannian SGD step scales with the gradient; an Adam step is ~lr long at any scale, and a spike
    after steady steps moves W by at most (1 - beta1) / sqrt(1 - beta2) (~3.2) lr."""
    w0 = Stiefel().random(12, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    w = StiefelParameter(w0.clone())
    opt = MixedOptimizer([w], stiefel_lr=0.01, stiefel_method="adam")
    w.grad = scale * torch.randn(12, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(4))
    opt.step()
    assert float((w.detach() - w0).norm()) == pytest.approx(0.01, rel=0.02)  # the first step: lr / 1
    for step in range(20):
        set_random_grads([w], seed=10 + step)
        w.grad.mul_(scale)
        opt.step()
    before = w.detach().clone()
    set_random_grads([w], seed=99)
    w.grad.mul_(1e4 * scale)
    opt.step()
    assert float((w.detach() - before).norm()) < (1 - 0.9) / (1 - 0.999) ** 0.5 * 0.01 * 1.05
    assert float(Stiefel().distance_to_manifold(w.detach())) < 1e-12


def test_stiefel_adam_state_round_trips_and_old_groups_step_as_sgd():
    torch.manual_seed(0)
    model = TinyModel()
    opt = MixedOptimizer(model.parameters(), lr=1e-2, stiefel_lr=0.05, stiefel_method="adam")
    for step in range(3):
        set_random_grads(model.parameters(), seed=step)
        opt.step()
    buffer = io.BytesIO()
    torch.save(opt.state_dict(), buffer)  # as a checkpoint does: no tensor shared with the live optimizer
    buffer.seek(0)
    twin_model = copy.deepcopy(model)
    twin_opt = MixedOptimizer(twin_model.parameters(), lr=1.0, stiefel_lr=1.0)  # sgd until loaded
    twin_opt.load_state_dict(torch.load(buffer))
    assert [g["stiefel_method"] for g in twin_opt.param_groups] == ["adam", "adam"]
    for m, o in ((model, opt), (twin_model, twin_opt)):
        set_random_grads(m.parameters(), seed=7)
        o.step()
    for a, b in zip(model.parameters(), twin_model.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    # a state dict saved before stiefel_method existed steps its Stiefel group as before: sgd
    legacy = copy.deepcopy(opt.state_dict())
    for group in legacy["param_groups"]:
        group.pop("stiefel_method")
    old = MixedOptimizer(copy.deepcopy(model).parameters())
    old.load_state_dict(legacy)
    stiefel = next(p for g in old.param_groups if g["stiefel"] for p in g["params"])
    w, g = stiefel.detach().numpy().copy(), np.random.default_rng(0).standard_normal(stiefel.shape)
    stiefel.grad = torch.from_numpy(g)
    old.step()
    np.testing.assert_allclose(stiefel.detach().numpy(), closed_form_stiefel_step(w, g, 0.05), atol=1e-12)


def test_unknown_stiefel_method_raises():
    with pytest.raises(ValueError, match="stiefel_method must be one of"):
        MixedOptimizer(TinyModel().parameters(), stiefel_method="rsgd")


def test_stiefel_projection_and_retraction_equal_geoopts():
    reference = geoopt.EuclideanStiefel()
    generator = torch.Generator().manual_seed(1)
    w = Stiefel().random(8, 3, dtype=torch.float64, generator=generator)
    g = torch.randn(2, 8, 3, generator=generator, dtype=torch.float64)
    torch.testing.assert_close(Stiefel().proju(w, g), reference.proju(w, g), rtol=0, atol=1e-14)
    tangent = Stiefel().proju(w, g)
    torch.testing.assert_close(Stiefel().retr(w, tangent), reference.retr(w, tangent), rtol=0, atol=1e-13)
    assert reference.check_point_on_manifold(Stiefel().retr(w, tangent))


def test_named_parameters_and_group_dicts_are_accepted():
    model = TinyModel()
    opt = MixedOptimizer([{"params": list(model.named_parameters()), "stiefel_lr": 0.3, "lr": 0.002}])
    assert [(g["stiefel"], g["lr"]) for g in opt.param_groups] == [(False, 0.002), (True, 0.3)]
    assert opt.param_groups[1]["param_names"] == ["spd.bimap_layers.0.weight", "spd.bimap_layers.1.weight"]


@pytest.mark.parametrize(
    "kwargs", [{"lr": -1.0}, {"stiefel_lr": float("nan")}, {"betas": (0.9, 1.0)}, {"weight_decay": -0.1}]
)
def test_bad_hyperparameters_raise(kwargs):
    with pytest.raises(ValueError, match="MixedOptimizer"):
        MixedOptimizer(TinyModel().parameters(), **kwargs)


def test_training_reduces_a_loss_and_keeps_weights_on_the_manifold():
    torch.manual_seed(0)
    model = TinyModel()
    generator = torch.Generator().manual_seed(1)
    data = torch.randn(16, 30, 6, generator=generator, dtype=torch.float64)
    x = data.mT @ data / 29
    with torch.no_grad():
        target = TinyModel()(x)  # a teacher of the same form: the loss can go to zero
    opt = MixedOptimizer(model.parameters(), lr=1e-2, stiefel_lr=5e-2)
    losses = []
    for _ in range(100):
        opt.zero_grad()
        loss = ((model(x) - target) ** 2).mean()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]
    for bimap in model.spd.bimap_layers:
        assert float(Stiefel().distance_to_manifold(bimap.weight.detach())) < 1e-12
