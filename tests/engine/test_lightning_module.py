from __future__ import annotations

import copy

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from cov2pose.engine.config import OptimConfig
from cov2pose.engine.training.lightning_module import NonFiniteLossError, PoseLitModule, forward_pose
from cov2pose.pose import TranslationNormalizer, add_distances, random_rotation


@pytest.fixture(scope="module")
def tiny_model():
    from cov2pose.models import build_model

    torch.manual_seed(0)
    return build_model(
        {
            "backbone": "efficientnet_lite0",
            "pretrained": False,
            "input_size": [64, 96],
            "head_dtype": "float64",
        }
    ).eval()


def _module(model, **optim_options):
    optim = OptimConfig(lr=1e-3, stiefel_lr=1e-2, plateau_factor=0.5, plateau_patience=4, **optim_options)
    normalizer = TranslationNormalizer(t_min=[-50.0, -50.0, 300.0], t_range=[100.0, 100.0, 200.0])
    return PoseLitModule(model, optim, normalizer, points=torch.randn(50, 3) * 30, diameter=100.0)


def test_cached_features_give_the_same_output_as_images(tiny_model):
    images = torch.randn(2, 3, 64, 96)
    with torch.no_grad():
        direct = forward_pose(tiny_model, {"image": images})
        cached = forward_pose(tiny_model, {"features": tiny_model.backbone(images)})
    for key in ("R", "t"):
        torch.testing.assert_close(direct[key], cached[key], rtol=0, atol=0)


def test_torch_add_distances_match_the_metrics_module():
    from cov2pose.metrics import add_batch, adi_batch

    gen = torch.Generator().manual_seed(0)
    points = torch.randn(200, 3, generator=gen, dtype=torch.float64) * 40
    R1, R2 = (
        random_rotation(4, generator=gen, dtype=torch.float64),
        random_rotation(4, generator=gen, dtype=torch.float64),
    )
    t1 = torch.randn(4, 3, generator=gen, dtype=torch.float64) * 10 + torch.tensor([0, 0, 500.0])
    t2 = t1 + torch.randn(4, 3, generator=gen, dtype=torch.float64) * 5
    np.testing.assert_allclose(
        add_distances(R1, t1, R2, t2, points, symmetric=False).numpy(),
        add_batch(R1.numpy(), t1.numpy(), R2.numpy(), t2.numpy(), points.numpy()),
        rtol=1e-10,
    )
    np.testing.assert_allclose(
        add_distances(R1, t1, R2, t2, points, symmetric=True).numpy(),
        adi_batch(R1.numpy(), t1.numpy(), R2.numpy(), t2.numpy(), points.numpy()),
        rtol=1e-10,
    )


def test_nan_loss_raises_a_clear_error(tiny_model):
    module = _module(tiny_model)
    with pytest.raises(NonFiniteLossError, match=r"training loss became nan.*checkpoints written before"):
        module._stop_if_not_finite(torch.tensor(float("nan")))
    module._stop_if_not_finite(torch.tensor(1.0))  # a finite loss passes


def test_training_step_normalises_targets_and_logs_parts(tiny_model):
    module = _module(tiny_model)
    logged = {}
    module.log = lambda name, value, **kw: logged.__setitem__(name, value)
    batch = {
        "image": torch.randn(2, 3, 64, 96),
        "R": torch.eye(3).expand(2, 3, 3).clone(),
        "t": torch.tensor([[0.0, 0.0, 400.0], [10.0, -5.0, 450.0]]),
    }
    loss = module.training_step(batch, 0)
    assert torch.isfinite(loss)
    assert {"train/loss", "train/rotation", "train/translation", "train/regularizer"} <= set(logged)
    assert any(k.startswith("reeig/lifted_") for k in logged)
    out = forward_pose(tiny_model, batch)
    t_norm = (batch["t"] - torch.tensor([-50.0, -50.0, 300.0])) / torch.tensor([100.0, 100.0, 200.0])
    expected = (out["t"] - t_norm).norm(dim=-1).mean()  # eq. 10's translation term
    torch.testing.assert_close(logged["train/translation"], expected.detach().float())


def test_optimizer_has_a_stiefel_and_a_euclidean_group_and_plateau_scheduler(tiny_model):
    module = _module(tiny_model)
    conf = module.configure_optimizers()

    def rates():  # what LearningRateMonitor logs as lr/<group name>
        return {g["name"]: g["lr"] for g in conf["optimizer"].param_groups}

    assert rates() == {"euclidean": 1e-3, "stiefel": 1e-2}
    assert [g["stiefel"] for g in conf["optimizer"].param_groups] == [False, True]
    scheduler = conf["lr_scheduler"]["scheduler"]
    assert isinstance(scheduler, torch.optim.lr_scheduler.ReduceLROnPlateau)
    assert conf["lr_scheduler"]["monitor"] == "val/loss"
    for _ in range(6):  # patience 4: the fifth epoch without improvement halves both groups
        scheduler.step(1.0)
    assert rates() == {"euclidean": 5e-4, "stiefel": 5e-3}


@pytest.mark.parametrize("method", ["sgd", "adam"])
def test_the_stiefel_method_reaches_the_optimizer(tiny_model, method):
    """One step of the module's optimizer moves the first BiMap as that method's closed form: sgd by
    stiefel_lr times the projected gradient, adam's first step by stiefel_lr in Frobenius norm."""
    model = copy.deepcopy(tiny_model)  # the fixture is shared: step a copy
    optimizer = _module(model, stiefel_method=method).configure_optimizers()["optimizer"]
    bimap = model.head.spdnet.bimap_layers[0].weight
    for p in model.parameters():
        p.grad = torch.randn_like(p, generator=torch.Generator().manual_seed(0)) if p is bimap else None
    before, tangent = bimap.detach().clone(), bimap.manifold.proju(bimap.detach(), bimap.grad)
    optimizer.step()
    assert float(tangent.norm()) > 2  # so that the two methods' step lengths differ
    length = 1e-2 if method == "adam" else 1e-2 * float(tangent.norm())
    assert float((bimap.detach() - before).norm()) == pytest.approx(length, rel=0.02)


def test_backbone_split_prefix_then_suffix_is_the_backbone(tiny_model):
    from cov2pose.engine.training.backbone_split import BackboneSplit

    split = BackboneSplit(tiny_model.backbone, 2)
    images = torch.randn(2, 3, 64, 96)
    with torch.no_grad():
        whole = tiny_model.backbone(images)
        parts = split.suffix(split.prefix(images))
        cached = forward_pose(tiny_model, {"features": split.prefix(images)}, split)
        direct = forward_pose(tiny_model, {"image": images})
    torch.testing.assert_close(parts, whole, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(cached["R"], direct["R"], rtol=1e-5, atol=1e-5)
    split.freeze_prefix()
    frozen = {id(p) for m in split.prefix_modules for p in m.parameters()}
    trainable = {id(p) for p in tiny_model.backbone.parameters() if p.requires_grad}
    assert frozen and trainable and not frozen & trainable
    assert {id(p) for p in tiny_model.backbone.model.conv_head.parameters()} <= trainable
    tiny_model.backbone.requires_grad_(True)  # leave the shared fixture as it was


def test_backbone_split_refuses_other_backbones_and_bad_counts(tiny_model):
    from cov2pose.engine.training.backbone_split import BackboneSplit

    with pytest.raises(ValueError, match=r"trainable_stages=9: expected an integer in \[0, 7\]"):
        BackboneSplit(tiny_model.backbone, 9)
    with pytest.raises(ValueError, match="EfficientNet/MobileNet-style"):
        BackboneSplit(torch.nn.Linear(2, 2), 1)


def test_warmup_cosine_factor_against_its_closed_form():
    import math

    from cov2pose.engine.training.lightning_module import warmup_cosine

    factor = warmup_cosine(total_steps=101, warmup_fraction=0.1)  # 10 warm-up steps, 90 decay steps
    assert factor(0) == pytest.approx(1 / 11) and factor(9) == pytest.approx(10 / 11)
    assert factor(10) == pytest.approx(1.0)
    for step in (10, 30, 55, 77, 100):
        assert factor(step) == pytest.approx(0.5 * (1 + math.cos(math.pi * (step - 10) / 90)))
    assert factor(100) == pytest.approx(0.0, abs=1e-12)
    assert warmup_cosine(5, 0.0)(0) == 1.0


def test_cosine_schedule_decays_both_learning_rates_to_zero_by_the_last_step(tiny_cfg):
    from cov2pose.engine.training.run import train

    seen = {}

    class _Record(pl.Callback):
        def on_train_batch_start(self, trainer, module, batch, batch_idx):
            seen[trainer.global_step] = [g["lr"] for g in trainer.optimizers[0].param_groups]

    cfg = tiny_cfg("optim.schedule=cosine", "optim.warmup_fraction=0.0", "trainer.max_epochs=2")
    [result] = train(cfg, callbacks=[_Record()])
    assert result.status == "finished"
    first, last = seen[min(seen)], seen[max(seen)]
    assert first == pytest.approx([cfg.optim.lr, cfg.optim.stiefel_lr])
    assert max(last) < 0.1 * min(first)  # the last step runs close to zero


def test_gradient_norm_is_logged_before_clipping(tiny_cfg):
    from cov2pose.engine.training.run import train

    before, after = [], []

    class _Record(pl.Callback):  # a second implementation: the flattened gradient's norm
        def on_before_optimizer_step(self, trainer, module, optimizer):
            before.append(
                torch.cat([p.grad.flatten() for p in module.parameters() if p.grad is not None]).norm()
            )

        def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
            after.append(
                torch.cat([p.grad.flatten() for p in module.parameters() if p.grad is not None]).norm()
            )

    clip = 1e-3
    cfg = tiny_cfg("trainer.max_epochs=1", f"optim.gradient_clip_val={clip}")
    recorded: dict[str, float] = {}

    class _Metrics(pl.Callback):
        def on_train_epoch_end(self, trainer, module):
            recorded.update({k: float(v) for k, v in trainer.callback_metrics.items() if "grad_norm" in k})

    [result] = train(cfg, callbacks=[_Record(), _Metrics()])
    assert result.status == "finished" and len(before) >= 2
    assert recorded["train/grad_norm_max"] == pytest.approx(float(max(before)), rel=1e-5)
    assert recorded["train/grad_norm"] == pytest.approx(float(torch.stack(before).mean()), rel=1e-5)
    assert min(before) > clip  # what is logged is the norm before clipping ...
    assert max(after) <= clip * (1 + 1e-3)  # ... which the step then clipped
