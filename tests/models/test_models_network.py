from __future__ import annotations

import pytest
import torch

from cov2pose.models import HEAD_NAMES, Cov2Pose, ModelConfig, build_model
from cov2pose.pose import random_rotation

# resnet10t: a small timm CNN (512 channels at stride 32); 128 x 128 input -> 4 x 4 map, N = 16
TINY = {"backbone": "resnet10t", "pretrained": False, "input_size": [128, 128], "head_dtype": "float32"}


def _images(batch=2, size=(128, 128), seed=0):
    return torch.randn(batch, 3, *size, generator=torch.Generator().manual_seed(seed))


def _targets(batch=2):
    g = torch.Generator().manual_seed(1)
    return random_rotation(batch, generator=g), torch.rand(batch, 3, generator=g)


@pytest.fixture(scope="module")
def tiny_model() -> Cov2Pose:
    torch.manual_seed(0)
    return build_model({**TINY, "head": "spd"})


def test_forward_shapes_and_rotations(tiny_model):
    assert tiny_model.feature_shape == (512, 4, 4)
    assert tiny_model.head.dims == [16, 8, 4]
    out = tiny_model(_images())
    assert out["R"].shape == (2, 3, 3) and out["t"].shape == (2, 3) and out["spd"].shape == (2, 4, 4)
    R = out["R"].detach()
    torch.testing.assert_close(R.mT @ R, torch.eye(3).expand(2, 3, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(2), atol=1e-5, rtol=0)


def test_gradients_reach_backbone_and_head(tiny_model, train_loss):
    tiny_model.train()
    tiny_model.zero_grad(set_to_none=True)
    out = tiny_model(_images())
    loss = train_loss("spd", out, *_targets())
    assert set(loss) >= {"loss", "rotation", "translation", "regularizer"}
    loss["loss"].backward()
    first_conv = next(tiny_model.backbone.parameters())
    assert first_conv.grad is not None and first_conv.grad.abs().sum() > 0
    for bimap in tiny_model.head.spdnet.bimap_layers:
        assert bimap.weight.grad is not None and torch.isfinite(bimap.weight.grad).all()
        assert bimap.weight.grad.abs().sum() > 0
    assert [type(layer).__name__ for layer in tiny_model.reeig_layers] == ["ReEig", "ReEig"]


def test_forward_is_the_composition_of_the_parts(tiny_model):
    tiny_model.eval()
    x = _images()
    with torch.no_grad():
        direct = tiny_model(x)
        parts = tiny_model.head(tiny_model.backbone(x))
    torch.testing.assert_close(direct["R"], parts["R"])
    torch.testing.assert_close(direct["t"], parts["t"])


@pytest.mark.parametrize("head", [h for h in HEAD_NAMES if h != "token_spd"])
def test_every_cnn_head_builds_and_runs(head, train_loss):
    torch.manual_seed(0)
    model = build_model({**TINY, "head": head})
    out = model(_images())
    assert out["R"].shape == (2, 3, 3) and torch.isfinite(out["t"]).all()
    loss = train_loss(head, out, *_targets())["loss"]
    loss.backward()
    assert torch.isfinite(loss)


def test_token_covariance_variant_on_a_tiny_vit(train_loss):
    torch.manual_seed(0)
    model = build_model(
        ModelConfig(backbone="vit_tiny_patch16_224", pretrained=False, input_size=(64, 64), head="token_spd")
    )
    assert model.backbone.kind == "tokens" and model.feature_shape == (16, 192)
    assert model.head.dims == [16, 8, 4]
    out = model(_images(size=(64, 64)))
    assert out["spd"].shape == (2, 4, 4)
    train_loss("token_spd", out, *_targets())["loss"].backward()
    assert model.backbone.model.patch_embed.proj.weight.grad.abs().sum() > 0


def test_pool_to_and_head_dtype():
    model = build_model({**TINY, "input_size": [256, 256], "pool_to": [4, 4], "head_dtype": "float64"})
    assert model.feature_shape == (512, 8, 8) and model.head.dims[0] == 16
    out = model(_images(size=(256, 256)))
    assert out["spd"].dtype == torch.float64 and out["R"].dtype == torch.float32


def test_frozen_backbone_gets_no_gradient_and_stays_in_eval(train_loss):
    model = build_model({**TINY, "freeze_backbone": True})
    model.train()
    assert not model.backbone.training and model.head.training
    out = model(_images())
    train_loss("spd", out, *_targets())["loss"].backward()
    assert all(p.grad is None for p in model.backbone.parameters())
    assert all(p.grad is not None for p in model.head.parameters())


def test_config_is_complete_and_rebuilds_the_same_network(tiny_model):
    cfg = tiny_model.config
    assert isinstance(cfg, ModelConfig) and ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.backbone == "resnet10t" and cfg.spd_dims is None and cfg.input_size == (128, 128)
    rebuilt = build_model(cfg)
    rebuilt.load_state_dict(tiny_model.state_dict())
    tiny_model.eval(), rebuilt.eval()
    x = _images()
    with torch.no_grad():
        torch.testing.assert_close(rebuilt(x)["R"], tiny_model(x)["R"])


@pytest.mark.parametrize(
    ("shape", "match"),
    [
        ((2, 3, 96, 128), r"\(B, 3, 128, 128\)"),  # wrong size
        ((2, 1, 128, 128), r"\(B, 3, 128, 128\)"),  # wrong channel count
        ((3, 128, 128), r"\(B, 3, 128, 128\)"),  # no batch dim
    ],
)
def test_wrong_images_are_refused_with_the_expected_shape(tiny_model, shape, match):
    with pytest.raises(ValueError, match=match):
        tiny_model(torch.zeros(shape))


def test_integer_images_are_refused(tiny_model):
    with pytest.raises(ValueError, match="float"):
        tiny_model(torch.zeros(2, 3, 128, 128, dtype=torch.uint8))


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ({"head": "spdnet"}, r"model.head='spdnet': expected one of .*gap_mlp"),
        ({"spd_dims": [16, 8, 3]}, "last size to be 4"),
        ({"head": "euler_spd", "spd_dims": [16, 8, 4]}, "last size to be 3"),
        ({"spd_dims": [17, 8, 4]}, "N = 16"),
        ({"input_size": [128]}, "input_size"),
        ({"input_size": [0, 128]}, "input_size"),
        ({"head_dtype": "float16"}, "head_dtype"),
        ({"reeig_eps": 0}, "reeig_eps"),
        ({"freeze_backbone": "yes"}, "freeze_backbone"),
        ({"pool_to": [2]}, "pool_to"),
        ({"head": "channel_spd", "pool_to": [2, 2]}, "pool_to"),
        ({"head": "token_spd"}, "ViT"),
        ({"backbone": "resnet10"}, r"model.backbone='resnet10': unknown backbone.*timm.list_models"),
        ({"pretrained": "imagenet-lite0"}, "efficientnet_lite0"),
        ({"input_size": [16, 16]}, "smaller than the 4 x 4"),
        ({"spd_dim": [16, 8, 4]}, r"unknown key 'model.spd_dim'; did you mean 'spd_dims'"),
    ],
)
def test_bad_config_is_refused_clearly(override, match):
    with pytest.raises(ValueError, match=match):
        build_model({**TINY, **override})


def test_weights_file_missing_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.safetensors"):
        build_model({**TINY, "weights": str(tmp_path / "nope.safetensors")})


def test_the_defaults_are_the_papers_network():
    # section 5.3: ImageNet-pretrained EfficientNet-B6 at 528 x 528, the SPD head, ReEig eps 1e-4
    cfg = ModelConfig()
    assert (cfg.backbone, cfg.pretrained, cfg.input_size) == ("tf_efficientnet_b6", True, (528, 528))
    assert (cfg.head, cfg.spd_dims, cfg.reeig_eps, cfg.head_dtype) == ("spd", None, 1e-4, "float64")
    assert cfg.without_downloads().pretrained is False and cfg.without_downloads().weights is None


def test_the_loss_regulariser_scales_with_its_weight(tiny_model, train_loss):
    # eq. 10: loss = rotation + translation + lambda * regulariser, so two lambdas differ by
    # (lambda_2 - lambda_1) * regulariser on the same output
    out = tiny_model(_images())
    R_gt, t_gt = _targets()
    a, b = train_loss("spd", out, R_gt, t_gt, 1e-3), train_loss("spd", out, R_gt, t_gt, 1.0)
    assert float(a["regularizer"].detach()) > 0
    torch.testing.assert_close(b["loss"] - a["loss"], (1.0 - 1e-3) * a["regularizer"])
    torch.testing.assert_close(a["loss"], a["rotation"] + a["translation"] + 1e-3 * a["regularizer"])
