"""cov2pose: direct 6-DoF object pose estimation with spatial covariance pooling and an SPD head.

Subpackages:
    spd      SPD-manifold deep learning (covariance pooling, BiMap, ReEig/LogEig, Stiefel optimizer)
    pose     rotation representations, the Cholesky pose codec, losses
    models   backbones, heads, the Cov2Pose network
    data     BOP / Cambridge / SPEED+ readers, the synthetic BOP generator, transforms
    metrics  ADD, ADD-S, ADD(-S), AUC, camera-pose errors, SPEED+ score
    render   the headless CPU renderer of the synthetic datasets
    viz      3D boxes on images, training and accuracy curves
    analysis the paper's Figure 1 study
    engine   configs, training, evaluation, prediction, the demo

Imports go down this list's layers only (tests/test_layering.py): cli -> engine -> {models, data, metrics,
viz, analysis} -> pose -> spd, with render beside spd.
"""

__version__ = "0.1.0"
