"""A partially frozen backbone: a fixed prefix and trainable last stages (``model.trainable_stages``).

For timm's EfficientNet / MobileNet family (``conv_stem -> bn1 -> blocks[0..S-1] -> conv_head -> bn2``):
the stem and the first ``S - k`` stages are frozen, the last ``k`` stages and the head convolution train.
With ``data.cache_features`` the frozen prefix runs once per image and only the suffix and the pose head run
in training: on a CPU this trains the late, low-resolution layers (where the spatial covariance is taken)
at a fraction of the cost of the full network. The forward pass of the network itself is unchanged, so
evaluation and prediction run the whole backbone as usual.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class BackboneSplit:
    """Split ``backbone`` (a :class:`cov2pose.models.Backbone`) into a frozen prefix and a trainable suffix.

    Args:
        backbone: the network's backbone; its timm model must have ``conv_stem``, ``bn1``, ``blocks``,
            ``conv_head`` and ``bn2``.
        trainable_stages: how many of the last stages of ``blocks`` train (0: only ``conv_head``/``bn2``).
    """

    def __init__(self, backbone: nn.Module, trainable_stages: int):
        timm_model = getattr(backbone, "model", None)
        needed = ("conv_stem", "bn1", "blocks", "conv_head", "bn2")
        if timm_model is None or not all(hasattr(timm_model, name) for name in needed):
            raise ValueError(
                "model.trainable_stages needs an EfficientNet/MobileNet-style timm backbone "
                f"({', '.join(needed)}); {getattr(backbone, 'name', type(backbone).__name__)!r} is not one; "
                "use model.freeze_backbone "
                "instead"
            )
        stages = len(timm_model.blocks)
        if not isinstance(trainable_stages, int) or not 0 <= trainable_stages <= stages:
            raise ValueError(
                f"model.trainable_stages={trainable_stages!r}: expected an integer in [0, {stages}]"
            )
        self.backbone = backbone
        self.model = timm_model
        self.k = trainable_stages
        cut = stages - trainable_stages
        self.prefix_modules: list[nn.Module] = [
            timm_model.conv_stem,
            timm_model.bn1,
            *timm_model.blocks[:cut],
        ]
        self.suffix_modules: list[nn.Module] = [
            *timm_model.blocks[cut:],
            timm_model.conv_head,
            timm_model.bn2,
        ]

    def freeze_prefix(self) -> None:
        """No gradients and fixed BatchNorm statistics for the prefix (call again after ``.train()``)."""
        for module in self.prefix_modules:
            module.requires_grad_(False)
            module.eval()

    def prefix(self, images: Tensor) -> Tensor:
        """(B, 3, H, W) normalised images -> the input of the first trainable stage."""
        x = images
        if getattr(self.backbone, "channels_last", False):
            x = x.contiguous(memory_format=torch.channels_last)
        with torch.no_grad():
            for module in self.prefix_modules:
                x = module(x)
        return x

    def suffix(self, x: Tensor) -> Tensor:
        """Prefix features -> the backbone's output feature map (B, C, h, w)."""
        if getattr(self.backbone, "channels_last", False):
            x = x.contiguous(memory_format=torch.channels_last)
        for module in self.suffix_modules:
            x = module(x)
        return x
