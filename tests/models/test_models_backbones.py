from __future__ import annotations

import pytest
import timm
import torch
from torch import nn

from cov2pose.models import PretrainedWeightsUnavailable, create_backbone, read_state_dict
from cov2pose.models import backbones as backbones_module


def test_paper_backbone_b6_gives_2304_channels_at_stride_32():
    backbone = create_backbone("tf_efficientnet_b6")
    assert backbone.kind == "map" and backbone.out_channels == 2304
    # The paper's 528 x 528 input -> 17 x 17 (TF "same" padding: ceil(528 / 32) = 17).
    assert backbone.output_shape((528, 528)) == (2304, 17, 17)
    assert backbone.output_shape((96, 64)) == (2304, 3, 2)


def test_any_timm_cnn_by_name():
    backbone = create_backbone("resnet10t")
    x = torch.randn(2, 3, 64, 96)
    assert backbone(x).shape == (2, 512, 2, 3)
    assert backbone.kind == "map" and backbone.out_channels == 512


def test_vit_gives_patch_tokens_without_the_class_token():
    backbone = create_backbone("vit_tiny_patch16_224", img_size=64).eval()
    assert backbone.kind == "tokens" and backbone.out_channels == 192 and backbone.num_prefix_tokens == 1
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        tokens = backbone(x)
        full = backbone.model.forward_features(x)
    assert tokens.shape == (2, 16, 192)  # (64 / 16)^2 patches
    torch.testing.assert_close(tokens, full[:, 1:])


def test_channels_last_gives_the_same_features():
    torch.manual_seed(0)
    a = create_backbone("resnet10t", channels_last=True).eval()
    b = create_backbone("resnet10t", channels_last=False).eval()
    b.load_state_dict(a.state_dict())
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(a(x), b(x), atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("suffix", [".safetensors", ".pth"])
def test_weights_from_a_local_file(tmp_path, suffix):
    torch.manual_seed(3)
    source = timm.create_model("resnet10t", num_classes=1000)
    path = tmp_path / f"weights{suffix}"
    if suffix == ".safetensors":
        from safetensors.torch import save_file

        save_file(source.state_dict(), str(path))
    else:
        torch.save({"state_dict": source.state_dict()}, path)  # a wrapped checkpoint is unwrapped
    backbone = create_backbone("resnet10t", weights=path)
    loaded = backbone.model.state_dict()
    for key, value in source.state_dict().items():
        if key.startswith("fc."):
            assert key not in loaded  # classifier dropped: only forward_features is used
        else:
            assert torch.equal(loaded[key], value), key


def test_weights_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.pth"):
        create_backbone("resnet10t", weights=tmp_path / "missing.pth")
    wrong = tmp_path / "wrong.pth"
    torch.save(timm.create_model("resnet18").state_dict(), wrong)
    with pytest.raises(ValueError, match="wrong.pth.*resnet10t"):
        create_backbone("resnet10t", weights=wrong)


class _Payload:  # an arbitrary Python object: pickled code, refused by weights_only loading
    pass


def test_pickled_code_is_refused(tmp_path):
    path = tmp_path / "pickled.pth"
    torch.save({"state_dict": {"w": torch.zeros(1)}, "extra": _Payload()}, path)
    with pytest.raises(ValueError, match="weights_only"):
        read_state_dict(path)


def test_unknown_backbone_name_lists_how_to_find_names():
    with pytest.raises(ValueError, match=r"efficientnet_b66.*tf_efficientnet_b6|timm.list_models") as info:
        create_backbone("tf_efficientnet_b66")
    assert "timm.list_models" in str(info.value)
    assert "tf_efficientnet_b6" in str(info.value)  # a close match is suggested


def test_bad_pretrained_values():
    with pytest.raises(ValueError, match="pretrained"):
        create_backbone("resnet10t", pretrained="imagenet")
    with pytest.raises(ValueError, match="efficientnet_lite0"):
        create_backbone("resnet10t", pretrained="imagenet-lite0")


def test_hub_unreachable_fails_at_once_with_a_clear_message(monkeypatch, tmp_path):
    import huggingface_hub.constants

    monkeypatch.setattr(backbones_module, "_hub_reachable", lambda *a, **k: False)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path))  # empty cache
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    with pytest.raises(PretrainedWeightsUnavailable, match="local weights file") as info:
        create_backbone("resnet10t", pretrained=True)
    assert "resnet10t" in str(info.value)


def test_hub_unreachable_reads_the_weights_from_the_local_hub_cache(monkeypatch, tmp_path):
    import huggingface_hub.constants
    import timm
    from safetensors.torch import save_file

    hub_id = timm.get_pretrained_cfg("resnet10t").hf_hub_id
    snapshot = tmp_path / f"models--{hub_id.replace('/', '--')}" / "snapshots" / "0123abcd"
    snapshot.mkdir(parents=True)
    (snapshot.parent.parent / "refs").mkdir()
    (snapshot.parent.parent / "refs" / "main").write_text("0123abcd")
    torch.manual_seed(3)
    weights = timm.create_model("resnet10t", pretrained=False).state_dict()
    save_file(weights, str(snapshot / "model.safetensors"))  # the hub cache's layout, as a download leaves it
    monkeypatch.setattr(backbones_module, "_hub_reachable", lambda *a, **k: False)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path))
    backbone = create_backbone("resnet10t", pretrained=True)
    loaded = backbone.model.state_dict()
    for key in ("conv1.0.weight", "layer4.0.conv2.weight"):
        torch.testing.assert_close(loaded[key], weights[key], rtol=0, atol=0)


class _FakeNHWCModel(nn.Module):
    """Stands in for timm models (Swin, ...) whose forward_features is channels-last (B, h, w, C)."""

    num_features = 5

    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(3, 5, 4, stride=4)

    def forward_features(self, x):
        return self.conv(x).permute(0, 2, 3, 1)


def test_nhwc_feature_maps_are_returned_as_nchw():
    model = _FakeNHWCModel()
    backbone = backbones_module.Backbone(model, "fake", "fake", channels_last=False)
    x = torch.randn(1, 3, 16, 8)
    assert backbone.kind == "map" and backbone.out_channels == 5
    torch.testing.assert_close(backbone(x), model.conv(x))


def test_a_saved_backbone_state_dict_loads_back(tmp_path):
    torch.manual_seed(4)
    source = create_backbone("resnet10t")
    path = tmp_path / "backbone.pth"
    torch.save(source.state_dict(), path)  # keys "model.conv1.0.weight", ...
    loaded = create_backbone("resnet10t", weights=path)
    for (ka, va), (kb, vb) in zip(source.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(va, vb)
