"""The Cov2Pose network: image -> backbone features -> covariance -> SPD head -> Cholesky pose decode.

    model = build_model({"backbone": "efficientnet_lite0", "pretrained": "imagenet-lite0",
                         "input_size": [256, 256], "head": "spd"})
    out = model(images)          # images (B, 3, 256, 256), normalised with model.backbone.mean / .std
    out["R"], out["t"]           # (B, 3, 3) rotation, (B, 3) translation in the normalised range
    loss = model.compute_loss(out, R_gt, t_gt_norm)["loss"]

The translation comes out normalised (supplementary A); the engine de-normalises it to millimetres with the
TranslationNormalizer it stores next to the checkpoint.
"""

from __future__ import annotations

import copy

import torch
from torch import Tensor, nn

from cov2pose.models.backbones import Backbone, create_backbone
from cov2pose.models.heads import HEAD_NAMES, PoseHead, build_head

DEFAULT_MODEL_CONFIG: dict = {
    "backbone": "tf_efficientnet_b6",  # any timm name; "efficientnet_lite0" = timm's tf_efficientnet_lite0
    "pretrained": False,  # False | True (timm hub) | "imagenet-lite0" (PyPI ImageNet Lite0, offline)
    "weights": None,  # local weights file (.safetensors / .pth state dict); overrides pretrained
    "input_size": [528, 528],  # [H, W] of the images the network takes
    "head": "spd",  # one of cov2pose.models.heads.HEAD_NAMES
    "spd_dims": None,  # [N, ..., 4] (3 for euler_spd), or null = auto_spd_dims(N)
    "pool_to": None,  # [h, w]: average-pool the feature map to h x w before the covariance, or null
    "reeig_eps": 1e-4,
    # "float32" | "float64": precision of covariance + SPD head + decode. float64: on ImageNet features at
    # 17 x 17 (condition ~1e7, benchmarks/bench_head_precision.py) float32 gradients agree to <= 3e-4, but
    # float32 ReEig output can turn slightly indefinite at that conditioning (rounding ~ eps32 * |X|), which
    # stops training at the Cholesky decode; float64 costs ~1.5x the head, under 1% of a training step.
    "head_dtype": "float64",
    "freeze_backbone": False,
    "channels_last": True,  # CNN backbones in channels_last memory format (faster on CPU)
    "cov_normalize": None,  # null | "trace": scale each covariance to mean eigenvalue 1
    "mlp_hidden": 256,  # hidden width of the "mlp" and "gap_mlp" heads
}
_DTYPES = {"float32": torch.float32, "float64": torch.float64}


class Cov2Pose(nn.Module):
    """Backbone + pose head. ``config`` is the full model config (it goes into checkpoint metadata)."""

    def __init__(self, backbone: Backbone, head: PoseHead, config: dict):
        super().__init__()
        self.backbone = backbone
        self.head = head
        self.config = copy.deepcopy(config)
        self.input_size = tuple(config["input_size"])
        self.freeze_backbone = bool(config.get("freeze_backbone", False))
        if self.freeze_backbone:
            self.backbone.requires_grad_(False)

    def forward(self, images: Tensor) -> dict[str, Tensor | None]:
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

    def compute_loss(self, out: dict, R_gt: Tensor, t_gt_norm: Tensor) -> dict[str, Tensor]:
        """The head's training loss: {"loss": total, plus its logged parts}."""
        return self.head.compute_loss(out, R_gt, t_gt_norm)

    @property
    def reeig_layers(self) -> list[nn.Module]:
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


def resolve_model_config(model_cfg: dict | None) -> dict:
    """``model_cfg`` with defaults filled in and every value checked; raises ValueError naming the key."""
    model_cfg = {} if model_cfg is None else model_cfg
    if not isinstance(model_cfg, dict):
        raise ValueError(f"model config must be a mapping, got {type(model_cfg).__name__}")
    unknown = sorted(set(model_cfg) - set(DEFAULT_MODEL_CONFIG))
    if unknown:
        raise ValueError(f"unknown model config key(s) {unknown}; valid keys: {sorted(DEFAULT_MODEL_CONFIG)}")
    cfg = {**copy.deepcopy(DEFAULT_MODEL_CONFIG), **copy.deepcopy(model_cfg)}
    size = cfg["input_size"]
    if isinstance(size, int) and not isinstance(size, bool):
        size = [size, size]
    if not (
        isinstance(size, (list, tuple))
        and len(size) == 2
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in size)
    ):
        raise ValueError(f"model.input_size: expected [H, W], positive integers, got {cfg['input_size']!r}")
    cfg["input_size"] = list(size)
    if cfg["head"] not in HEAD_NAMES:
        raise ValueError(f"model.head: unknown head {cfg['head']!r}; choose one of: {', '.join(HEAD_NAMES)}")
    if cfg["head_dtype"] not in _DTYPES:
        raise ValueError(f"model.head_dtype: expected 'float32' or 'float64', got {cfg['head_dtype']!r}")
    eps = cfg["reeig_eps"]
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not eps > 0:
        raise ValueError(f"model.reeig_eps: expected a positive number, got {eps!r}")
    if cfg["pool_to"] is not None:
        cfg["pool_to"] = list(cfg["pool_to"]) if isinstance(cfg["pool_to"], (list, tuple)) else cfg["pool_to"]
    if cfg["spd_dims"] is not None and isinstance(cfg["spd_dims"], tuple):
        cfg["spd_dims"] = list(cfg["spd_dims"])
    for key in ("freeze_backbone", "channels_last"):
        if not isinstance(cfg[key], bool):
            raise ValueError(f"model.{key}: expected true or false, got {cfg[key]!r}")
    return cfg


def build_model(model_cfg: dict | None = None) -> Cov2Pose:
    """Build a Cov2Pose network from a model config (keys and defaults: ``DEFAULT_MODEL_CONFIG``).

    Checks the config before building anything heavy and runs one dummy image through the backbone to learn
    the feature shape, from which the covariance size N and the automatic SPD sizes follow.
    To rebuild a trained model from its checkpoint config without fetching weights again, pass
    ``{**config, "pretrained": False, "weights": None}`` and load the checkpoint's state dict.
    """
    cfg = resolve_model_config(model_cfg)
    input_size = tuple(cfg["input_size"])
    backbone = create_backbone(
        cfg["backbone"],
        pretrained=cfg["pretrained"],
        weights=cfg["weights"],
        channels_last=cfg["channels_last"],
        **_size_kwargs(cfg["backbone"], input_size),
    )
    try:
        feature_shape = backbone.output_shape(input_size)
    except (RuntimeError, AssertionError, ValueError) as exc:
        raise ValueError(
            f"model.input_size {list(input_size)} does not fit backbone {cfg['backbone']!r}: {exc}"
        ) from exc
    head = build_head(
        cfg["head"],
        feature_shape,
        spd_dims=cfg["spd_dims"],
        pool_to=cfg["pool_to"],
        reeig_eps=float(cfg["reeig_eps"]),
        dtype=_DTYPES[cfg["head_dtype"]],
        cov_normalize=cfg["cov_normalize"],
        mlp_hidden=cfg["mlp_hidden"],
    )
    model = Cov2Pose(backbone, head, cfg)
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
