"""The network's settings: what :func:`~cov2pose.models.build_model` takes and a checkpoint stores.

The defaults are the paper's (section 5.3): an ImageNet-pretrained EfficientNet-B6 at 528 x 528, whose
17 x 17 feature map gives a 289 x 289 spatial covariance, through the SPD head with ReEig eps 1e-4.
"""

from __future__ import annotations

from dataclasses import dataclass

from cov2pose._typed_config import (
    Section,
    check_bool,
    check_choice,
    check_int,
    check_ints,
    check_number,
    check_str,
    normalise,
)

HEAD_DTYPES = ("float32", "float64")


@dataclass(frozen=True)
class ModelConfig(Section):
    """The network: backbone, input size and pose head (keys of the ``model`` section of a config)."""

    backbone: str = "tf_efficientnet_b6"  # any timm name; "efficientnet_lite0" = timm's tf_efficientnet_lite0
    pretrained: bool | str = True  # False | True (timm hub) | "imagenet-lite0" (PyPI ImageNet Lite0, offline)
    weights: str | None = None  # local weights file (.safetensors / .pth state dict); overrides pretrained
    input_size: tuple[int, int] = (528, 528)  # (H, W) of the images the network takes
    head: str = "spd"  # one of cov2pose.models.HEAD_NAMES
    spd_dims: tuple[int, ...] | None = None  # (N, ..., 4) (3 for euler_spd), or None = auto_spd_dims(N)
    pool_to: tuple[int, int] | None = None  # (h, w): average-pool the feature map before the covariance
    reeig_eps: float = 1e-4
    reeig: bool = True  # false: the SPD heads without ReEig (a plain BiMap stack; an ablation control)
    # "float32" | "float64": precision of covariance + SPD head + decode. float64: on ImageNet features at
    # 17 x 17 (condition ~1e7, benchmarks/bench_head_precision.py) float32 gradients agree to <= 3e-4, but
    # float32 ReEig output can turn slightly indefinite at that conditioning (rounding ~ eps32 * |X|), which
    # stops training at the Cholesky decode; float64 costs ~1.5x the head, under 1% of a training step.
    head_dtype: str = "float64"
    freeze_backbone: bool = False
    channels_last: bool = True  # CNN backbones in channels_last memory format (faster on CPU)
    cov_normalize: str | None = None  # None | "trace": scale each covariance to mean eigenvalue 1
    mlp_hidden: int = 256  # hidden width of the "mlp" and "gap_mlp" heads

    def __post_init__(self) -> None:
        from cov2pose.models.backbones import PRETRAINED_CHOICES, timm_architecture
        from cov2pose.models.heads import HEAD_NAMES

        timm_architecture(self.backbone)  # an unknown name fails here, before anything heavy is built
        size = self.input_size
        size = [size, size] if isinstance(size, int) and not isinstance(size, bool) else size
        pretrained = False if self.pretrained is None else self.pretrained
        normalise(
            self,
            pretrained=check_choice("model.pretrained", pretrained, PRETRAINED_CHOICES),
            weights=check_str("model.weights", self.weights, optional=True),
            input_size=check_ints("model.input_size", size, 2, what="[height, width], two positive integers"),
            spd_dims=check_ints("model.spd_dims", self.spd_dims, optional=True),
            pool_to=check_ints(
                "model.pool_to", self.pool_to, 2, optional=True, what="[h, w], positive integers"
            ),
            reeig_eps=check_number("model.reeig_eps", self.reeig_eps, 0.0, open_low=True),
        )
        check_choice("model.head", self.head, HEAD_NAMES)
        check_choice("model.head_dtype", self.head_dtype, HEAD_DTYPES)
        check_bool("model.freeze_backbone", self.freeze_backbone)
        check_bool("model.reeig", self.reeig)
        check_bool("model.channels_last", self.channels_last)
        check_choice("model.cov_normalize", self.cov_normalize, (None, "trace"))
        check_int("model.mlp_hidden", self.mlp_hidden, 1)

    def without_downloads(self) -> ModelConfig:
        """The same network with random initial weights, for rebuilding a trained model from its weights."""
        return self.replace(pretrained=False, weights=None)
