"""The network's settings: what :func:`~cov2pose.models.build_model` takes and a checkpoint stores.

The defaults are the paper's (section 5.3): an ImageNet-pretrained EfficientNet-B6 at 528 x 528, whose
17 x 17 feature map gives a 289 x 289 spatial covariance, through the SPD head with ReEig eps 1e-4.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

from pydantic import BeforeValidator, Field, Strict, field_validator

from cov2pose._typed_config import Expect, Name, Section

PositiveInts = Annotated[tuple[Annotated[int, Field(ge=1)], ...], Strict(False), Field(min_length=1)]
Pair = Annotated[tuple[Annotated[int, Field(ge=1)], Annotated[int, Field(ge=1)]], Strict(False)]


def _square(size: Any) -> Any:
    return [size, size] if isinstance(size, int) and not isinstance(size, bool) else size


class ModelConfig(Section):
    """The network: backbone, input size and pose head (keys of the ``model`` section of a config)."""

    prefix: ClassVar[str] = "model"

    backbone: Annotated[str, Expect("a timm model name")] = "tf_efficientnet_b6"
    """Any timm name; "efficientnet_lite0" = timm's tf_efficientnet_lite0."""
    pretrained: Annotated[
        bool | Literal["imagenet-lite0"],
        BeforeValidator(lambda v: False if v is None else v),
        Expect("false, true or 'imagenet-lite0'"),
    ] = True
    """false | true (timm hub) | "imagenet-lite0" (PyPI ImageNet Lite0 weights, offline)."""
    weights: Name | None = None
    """A local weights file (.safetensors / .pth state dict); overrides pretrained."""
    input_size: Annotated[
        Pair, BeforeValidator(_square), Expect("[height, width], two positive integers")
    ] = (528, 528)
    """(H, W) of the images the network takes."""
    head: Annotated[str, Expect("one of cov2pose.models.HEAD_NAMES")] = "spd"
    """The pose head: spd, channel_spd, log_tangent, euler_spd, mlp or gap_mlp."""
    spd_dims: PositiveInts | None = None
    """(N, ..., 4) (3 for euler_spd), or null: auto_spd_dims(N)."""
    pool_to: Annotated[Pair, Expect("[h, w], positive integers")] | None = None
    """(h, w): average-pool the feature map before the covariance."""
    reeig_eps: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1e-4
    """ReEig's threshold: eigenvalues below it are raised to it."""
    reeig: bool = True
    """false: the SPD heads without ReEig (a plain BiMap stack; an ablation control)."""
    head_dtype: Literal["float32", "float64"] = "float64"
    """Precision of covariance + SPD head + decode. float64: on ImageNet features at 17 x 17 (condition
    ~1e7, benchmarks/bench_head_precision.py) float32 gradients agree to <= 3e-4, but float32 ReEig output
    can turn slightly indefinite at that conditioning (rounding ~ eps32 * |X|), which stops training at
    the Cholesky decode; float64 costs ~1.5x the head, under 1% of a training step."""
    freeze_backbone: bool = False
    channels_last: bool = True
    """CNN backbones in channels_last memory format (faster on CPU)."""
    cov_normalize: Literal["trace"] | None = None
    """null | "trace": scale each covariance to mean eigenvalue 1."""
    mlp_hidden: Annotated[int, Field(ge=1)] = 256
    """Hidden width of the "mlp" and "gap_mlp" heads."""

    @field_validator("backbone")
    @classmethod
    def _known_backbone(cls, name: str) -> str:
        from cov2pose.models.backbones import timm_architecture

        timm_architecture(name)  # an unknown name fails here, before anything heavy is built
        return name

    @field_validator("head")
    @classmethod
    def _known_head(cls, name: str) -> str:
        from cov2pose.models.heads import HEAD_NAMES

        if name not in HEAD_NAMES:
            raise ValueError("expected one of " + ", ".join(map(repr, HEAD_NAMES)))
        return name

    def without_downloads(self) -> ModelConfig:
        """The same network with random initial weights, for rebuilding a trained model from its weights."""
        return self.replace(pretrained=False, weights=None)
