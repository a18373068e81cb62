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

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        ".bop": (
            "BOPObjectDataset",
            "train_val_split",
            "train_val_indices",
            "load_models_info",
            "load_model_points",
        ),
        ".results": ("write_results_csv", "read_results_csv"),
        ".splits": ("paper_splits",),
        ".cambridge": ("CambridgeLandmarksDataset",),
        ".speedplus": ("SpeedPlusDataset",),
        ".transforms": ("PoseTransform", "PhotometricAugmentation", "collate_samples"),
    },
)
