"""cov2pose.models: timm backbones, pose heads and the Cov2Pose network.

``build_model(ModelConfig(...))`` is the entry point; ``network.py`` holds the forward pass in a few lines.
"""

from cov2pose.models.backbones import Backbone, PretrainedWeightsUnavailable, create_backbone, read_state_dict
from cov2pose.models.config import ModelConfig
from cov2pose.models.features import extract_features
from cov2pose.models.heads import (
    HEAD_NAMES,
    CovarianceMLPHead,
    EulerSPDHead,
    GlobalPoolMLPHead,
    PoseHead,
    SPDPoseHead,
    auto_spd_dims,
    build_head,
)
from cov2pose.models.network import Cov2Pose, build_model

__all__ = [
    "HEAD_NAMES",
    "Backbone",
    "Cov2Pose",
    "CovarianceMLPHead",
    "EulerSPDHead",
    "GlobalPoolMLPHead",
    "ModelConfig",
    "PoseHead",
    "PretrainedWeightsUnavailable",
    "SPDPoseHead",
    "auto_spd_dims",
    "build_head",
    "build_model",
    "create_backbone",
    "extract_features",
    "read_state_dict",
]
