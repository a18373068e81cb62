"""loss.kind: the paper's loss, the symmetry-aware rotation loss and the point loss of the symmetry pilot."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cov2pose.engine.config import OptimConfig, load_config
from cov2pose.engine.training.lightning_module import PoseLitModule
from cov2pose.pose import TranslationNormalizer, random_rotation, rotation_from_axis_angle


class _FixedHead(torch.nn.Module):
    """Stands in for a network: ``head(features)`` returns the pose in ``features`` unchanged."""

    def forward(self, features):
        return features


class _Network(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.head = _FixedHead()
        self.reeig_layers = []


def _module(kind, points=None, symmetric=False, symmetries=None, translation_weight=1.0):
    normalizer = TranslationNormalizer(t_min=[-50.0, -50.0, 300.0], t_range=[100.0, 100.0, 200.0])
    return PoseLitModule(
        _Network(),
        OptimConfig(),
        normalizer,
        points=points,
        diameter=80.0,
        symmetric=symmetric,
        loss_kind=kind,
        symmetries=symmetries,
        loss_weight=0.0,
        translation_weight=translation_weight,
    )


def _batch(R_pred, t_pred_norm, R_gt, t_gt):
    out = {"R": R_pred, "t": t_pred_norm, "u": R_pred[..., :, 0], "v": R_pred[..., :, 1]}
    return {"features": out, "R": R_gt, "t": t_gt}


def _about_z(angle):
    return rotation_from_axis_angle(torch.tensor([[0.0, 0.0, angle]]))


def test_symmetric_loss_forgives_a_turn_about_the_axis_that_the_paper_loss_charges():
    R_gt = random_rotation(1, generator=torch.Generator().manual_seed(1))
    t_gt = torch.tensor([[0.0, 0.0, 400.0]])
    t_norm = torch.tensor([[0.5, 0.5, 0.5]])
    batch = _batch(R_gt @ _about_z(1.0), t_norm, R_gt, t_gt)
    cup = {"discrete": [], "axis": [0.0, 0.0, 1.0]}
    _, paper = _module("pose")._loss(batch)
    _, symmetric = _module("symmetric", symmetries=cup)._loss(batch)
    assert paper["rotation"].item() == pytest.approx(1.0, abs=1e-5)
    assert symmetric["rotation"].item() == pytest.approx(0.0, abs=1e-3)
    tilted = _batch(R_gt @ rotation_from_axis_angle(torch.tensor([[0.3, 0.0, 0.0]])), t_norm, R_gt, t_gt)
    _, symmetric = _module("symmetric", symmetries=cup)._loss(tilted)
    assert symmetric["rotation"].item() == pytest.approx(0.3, abs=1e-4)  # a tilt of the axis is an error


def test_symmetric_loss_takes_the_closest_discrete_symmetry():
    half_turn = rotation_from_axis_angle(torch.tensor([[math.pi, 0.0, 0.0]]))[0].tolist()
    R_gt = random_rotation(3, generator=torch.Generator().manual_seed(2))
    flipped = R_gt @ torch.tensor(half_turn)
    batch = _batch(flipped, torch.full((3, 3), 0.5), R_gt, torch.tensor([[0.0, 0.0, 400.0]] * 3))
    _, parts = _module("symmetric", symmetries={"discrete": [half_turn], "axis": None})._loss(batch)
    assert parts["rotation"].item() == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize("symmetric", [False, True])
def test_point_loss_is_add_or_adi_over_the_diameter(symmetric):
    from cov2pose.metrics import add_batch, adi_batch

    gen = torch.Generator().manual_seed(3)
    points = torch.randn(60, 3, generator=gen) * 30
    R, R_gt = random_rotation(4, generator=gen), random_rotation(4, generator=gen)
    t_norm = torch.rand(4, 3, generator=gen)
    t_gt = torch.tensor([[10.0, -20.0, 420.0]]).expand(4, 3)
    module = _module("points", points=points, symmetric=symmetric)
    _, parts = module._loss(_batch(R, t_norm, R_gt, t_gt))
    t_mm = (
        t_norm.double() * torch.tensor([100.0, 100.0, 200.0]).double() + torch.tensor([-50.0, -50.0, 300.0])
    ).numpy()
    args = (R.double().numpy(), t_mm, R_gt.double().numpy(), t_gt.double().numpy(), points.double().numpy())
    expected = (adi_batch if symmetric else add_batch)(*args).mean() / 80.0
    assert parts["points"].item() == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize("kind", ["pose", "symmetric"])
def test_translation_weight_scales_the_normalised_translation_error(kind):
    R_gt = random_rotation(2, generator=torch.Generator().manual_seed(4))
    t_gt = torch.tensor([[0.0, 0.0, 400.0]] * 2)  # normalised: (0.5, 0.5, 0.5)
    t_norm = torch.tensor([[0.5, 0.8, 0.5], [0.5, 0.5, 0.1]])  # 0.3 and 0.4 off: mean 0.35
    batch = _batch(R_gt @ _about_z(0.2), t_norm, R_gt, t_gt)
    symmetries = {"discrete": [], "axis": None}
    _, parts = _module(kind, symmetries=symmetries, translation_weight=3.0)._loss(batch)
    assert parts["translation"].item() == pytest.approx(0.35, abs=1e-5)
    assert parts["rotation"].item() == pytest.approx(0.2, abs=1e-4)
    assert parts["loss"].item() == pytest.approx(0.2 + 3.0 * 0.35, abs=1e-4)


def test_the_config_carries_the_translation_weight_and_defaults_to_the_papers():
    assert load_config("lmo").loss.translation_weight == 1.0
    assert load_config("benchmark", ["loss.translation_weight=4"]).loss.translation_weight == 4.0
    with pytest.raises(ValueError, match="loss.translation_weight=-1"):
        load_config("benchmark", ["loss.translation_weight=-1"])
    assert (
        load_config("lmo", ["model.head=euler_spd", "loss.translation_weight=2"]).loss.translation_weight == 2
    )


@pytest.mark.parametrize(
    "overrides", [["loss.kind=points"], ["model.head=log_tangent"]], ids=["point loss", "log-tangent loss"]
)
def test_a_translation_weight_for_a_loss_without_that_term_is_refused(overrides):
    with pytest.raises(ValueError, match="loss.translation_weight=3 weighs eq. 10's translation term"):
        load_config("lmo", [*overrides, "loss.translation_weight=3"])
    load_config("lmo", overrides)  # the default weight is fine


def test_the_point_loss_needs_model_points():
    batch = _batch(torch.eye(3)[None], torch.full((1, 3), 0.5), torch.eye(3)[None], torch.zeros(1, 3))
    with pytest.raises(ValueError, match="model points"):
        _module("points", points=None)._loss(batch)


def test_an_unknown_loss_kind_names_the_registered_ones():
    known = "log_tangent, points, pose, pose_without_6d, symmetric"
    with pytest.raises(ValueError, match=f"'pose_loss'.*{known}"):
        _module("pose_loss")


@pytest.mark.parametrize("head", ["log_tangent", "euler_spd"])
def test_heads_with_their_own_loss_refuse_another_kind(head):
    with pytest.raises(ValueError, match="loss.kind='symmetric'"):
        load_config("lmo", [f"model.head={head}", "loss.kind=symmetric"])


def test_training_a_symmetric_object_with_the_symmetric_loss(tiny_cfg, tmp_path, small_synth):
    from cov2pose.engine.config import apply_overrides
    from cov2pose.engine.training.run import train

    root = small_synth("cup", ["cup"])
    cfg = apply_overrides(tiny_cfg("trainer.max_epochs=1", "loss.kind=symmetric"), [f"data.root={root}"])
    [result] = train(cfg)
    assert result.status == "finished"
    from cov2pose.engine.checkpoint import read_card

    card = read_card(result.best)
    assert card.symmetries["axis"] == [0.0, 0.0, 1.0]
    assert np.isfinite(card.metrics["val/loss"])


def test_training_ablation_c_runs_on_the_log_tangent_loss(tiny_cfg):
    from cov2pose.engine.checkpoint import read_card
    from cov2pose.engine.training.run import train

    [result] = train(tiny_cfg("trainer.max_epochs=1", "model.head=log_tangent"))
    assert result.status == "finished"
    metrics = read_card(result.best).metrics
    assert np.isfinite(metrics["val/loss"]) and "val/regularizer" not in metrics  # not eq. 10's parts
