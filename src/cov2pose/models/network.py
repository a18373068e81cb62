"""The Cov2Pose network: image -> backbone features -> covariance -> SPD head -> Cholesky pose decode.

    model = build_model(ModelConfig(backbone="efficientnet_lite0", pretrained="imagenet-lite0",
                                    input_size=(256, 256), head="spd"))
    out = model(images)          # images (B, 3, 256, 256), normalised with model.backbone.mean / .std
    out["R"], out["t"]           # (B, 3, 3) rotation, (B, 3) translation in the normalised range

The network only predicts; its training loss is ``cov2pose.pose.LOSSES[...]`` (the engine picks it from the
config's ``loss.kind``).

The translation comes out normalised (supplementary A); the engine de-normalises it to millimetres with the
TranslationNormalizer it stores next to the checkpoint.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import Tensor, nn

from cov2pose.models.backbones import Backbone, create_backbone
from cov2pose.models.config import ModelConfig
from cov2pose.models.heads import PoseHead, PoseOutput, build_head
from cov2pose.spd import ReEig

_DTYPES = {"float32": torch.float32, "float64": torch.float64}


class Cov2Pose(nn.Module):
    """Backbone + pose head. ``config`` is the network's ModelConfig (it goes into checkpoint metadata)."""

    feature_shape: tuple[int, ...]  # the backbone's output for one image; set by build_model

    def __init__(self, backbone: Backbone, head: PoseHead, config: ModelConfig):
        super().__init__()
        self.backbone = backbone
        self.head = head
        self.config = config
        self.input_size = config.input_size
        self.freeze_backbone = config.freeze_backbone
        if self.freeze_backbone:
            self.backbone.requires_grad_(False)

    def forward(self, images: Tensor) -> PoseOutput:
        """images (B, 3, H, W) -> {"R": (B, 3, 3), "t": (B, 3) normalised, "u", "v": (B, 3), "spd"}."""
        self.check_images(images)
        features = self.extract_features(images)  # (B, C, h, w) CNN map, or (B, T, D) ViT patch tokens
        covariance = self.head.pool(features)  # (B, N, N) second-order pooling (a vector for gap_mlp)
        spd = self.head.reduce(covariance)  # (B, 4, 4) by BiMap + ReEig layers (a 9-vector for MLP heads)
        return self.head.decode(spd)  # Cholesky factor -> t and the 6D (u, v) -> R by Gram-Schmidt

    def extract_features(self, images: Tensor) -> Tensor:
        if self.freeze_backbone:
            with torch.no_grad():
                return self.backbone(images)
        return self.backbone(images)

    @property
    def reeig_layers(self) -> list[ReEig]:
        """The head's ReEig modules; ``last_lifted_fraction`` of each says how much it lifted in the last
        forward pass (all zeros: the ReEig layers did nothing and the SPD head acted as one linear map)."""
        return self.head.reeig_layers

    def train(self, mode: bool = True) -> Cov2Pose:
        super().train(mode)
        if self.freeze_backbone:
            self.backbone.eval()  # frozen BatchNorm statistics too
        return self

    def check_images(self, images: Tensor) -> None:
        h, w = self.input_size
        if not isinstance(images, Tensor) or images.ndim != 4 or tuple(images.shape[1:]) != (3, h, w):
            got = tuple(images.shape) if isinstance(images, Tensor) else type(images).__name__
            raise ValueError(
                f"Cov2Pose: expected images of shape (B, 3, {h}, {w}) (RGB at the model's input_size), "
                f"got {got}"
            )
        if not images.is_floating_point():
            raise ValueError(f"Cov2Pose: expected float images (normalised), got dtype {images.dtype}")


def build_model(config: ModelConfig | Mapping | None = None) -> Cov2Pose:
    """Build a Cov2Pose network from a :class:`ModelConfig` (or a mapping of its fields; None: the defaults).

    Runs one dummy image through the backbone to learn the feature shape, from which the covariance size N and
    the automatic SPD sizes follow. To rebuild a trained model from its checkpoint without fetching weights
    again, pass ``config.without_downloads()`` and load the checkpoint's state dict.
    """
    if not isinstance(config, ModelConfig):
        config = ModelConfig.from_dict(config, source="model config", prefix="model")
    backbone = create_backbone(
        config.backbone,
        pretrained=config.pretrained,
        weights=config.weights,
        channels_last=config.channels_last,
        **_size_kwargs(config.backbone, config.input_size),
    )
    try:
        feature_shape = backbone.output_shape(config.input_size)
    except (RuntimeError, AssertionError, ValueError) as exc:
        raise ValueError(
            f"model.input_size {list(config.input_size)} does not fit backbone {config.backbone!r}: {exc}"
        ) from exc
    head = build_head(
        config.head,
        feature_shape,
        spd_dims=config.spd_dims,
        pool_to=config.pool_to,
        reeig_eps=config.reeig_eps,
        reeig=config.reeig,
        dtype=_DTYPES[config.head_dtype],
        cov_normalize=config.cov_normalize,
        mlp_hidden=config.mlp_hidden,
    )
    model = Cov2Pose(backbone, head, config)
    model.feature_shape = feature_shape
    return model


def _size_kwargs(name: str, input_size: tuple[int, int]) -> dict:
    """ViT-style timm models fix their token grid at construction: build them for ``input_size``."""
    import timm

    architecture = name if timm.is_model(name) else None
    if architecture is None:
        return {}
    cfg = timm.get_pretrained_cfg(architecture)
    fixed = bool(getattr(cfg, "fixed_input_size", False)) if cfg is not None else False
    return {"img_size": list(input_size)} if fixed else {}
