"""cov2pose.data: dataset readers and transforms.

Submodules (imported on first use, so ``import cov2pose.data`` stays cheap):

    bop          BOPObjectDataset (one target object), models_info / PLY / targets readers, results CSV
    cambridge    CambridgeLandmarksDataset (absolute camera pose regression)
    speedplus    SpeedPlusDataset (spacecraft pose)
    transforms   full-image resize, ImageNet normalisation, seedable photometric augmentation, collate
    synthetic    the CPU-rendered synthetic BOP generator
"""

from __future__ import annotations

from cov2pose._lazy import lazy_exports

_LAZY = {
    "BOPObjectDataset": "cov2pose.data.bop",
    "train_val_split": "cov2pose.data.bop",
    "train_val_indices": "cov2pose.data.bop",
    "load_models_info": "cov2pose.data.bop",
    "load_model_points": "cov2pose.data.bop",
    "write_results_csv": "cov2pose.data.results",
    "read_results_csv": "cov2pose.data.results",
    "paper_splits": "cov2pose.data.splits",
    "CambridgeLandmarksDataset": "cov2pose.data.cambridge",
    "SpeedPlusDataset": "cov2pose.data.speedplus",
    "PoseTransform": "cov2pose.data.transforms",
    "PhotometricAugmentation": "cov2pose.data.transforms",
    "collate_samples": "cov2pose.data.transforms",
}

__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
