"""cov2pose.models: timm backbones, pose heads and the Cov2Pose network.

``build_model(model_cfg)`` is the entry point; ``network.py`` holds the forward pass in a few lines.
"""

from cov2pose.models.backbones import Backbone, PretrainedWeightsUnavailable, create_backbone, read_state_dict
from cov2pose.models.heads import (
    HEAD_NAMES,
    CovarianceMLPHead,
    EulerSPDHead,
    GlobalPoolMLPHead,
    LogTangentHead,
    PoseHead,
    SPDPoseHead,
    auto_spd_dims,
    build_head,
)
from cov2pose.models.network import DEFAULT_MODEL_CONFIG, Cov2Pose, build_model, resolve_model_config

__all__ = [
    "DEFAULT_MODEL_CONFIG",
    "HEAD_NAMES",
    "Backbone",
    "Cov2Pose",
    "CovarianceMLPHead",
    "EulerSPDHead",
    "GlobalPoolMLPHead",
    "LogTangentHead",
    "PoseHead",
    "PretrainedWeightsUnavailable",
    "SPDPoseHead",
    "auto_spd_dims",
    "build_head",
    "build_model",
    "create_backbone",
    "read_state_dict",
    "resolve_model_config",
]
