"""cov2pose: direct 6-DoF object pose estimation with spatial covariance pooling and an SPD head.

Subpackages:
    spd      SPD-manifold deep learning (covariance pooling, BiMap, ReEig/LogEig, Stiefel optimizer)
    pose     rotation representations, the Cholesky pose codec, losses
    models   backbones, heads, the Cov2Pose network
    data     BOP / Cambridge / SPEED+ readers, the synthetic BOP generator, transforms
    metrics  ADD, ADD-S, ADD(-S), AUC, camera-pose errors, SPEED+ score
    engine   training, evaluation, prediction
"""

__version__ = "0.1.0"
