"""cov2pose.engine: the rooms training/ (Lightning), inference/ (prediction, evaluation, export) and studies/
(demo, benchmark, ablations, Figure 1), on the shared config and model card / checkpoints.

    load_config(path_or_name, overrides)      a Config: YAML over the paper's defaults, dotted overrides
    train(cfg)                                one model per object; best/last .safetensors + resumable .ckpt
    evaluate(checkpoint, data_root, out_dir)  results.csv, metrics.json, report.md, vis/
    predict(checkpoint, images, out_csv)      poses for images without ground truth
    load_pose_model(path)                     (network, model card) from a checkpoint, without running pickles
    run_demo(out, quick)                      synthesise, train, evaluate on a CPU

Names are imported on first use, so ``import cov2pose.engine`` stays cheap.
"""

from __future__ import annotations

from cov2pose._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        ".config": ("Config", "load_config"),
        ".training.run": ("train", "train_object"),
        ".inference.evaluation": ("evaluate",),
        ".inference.prediction": ("predict", "PosePredictor"),
        ".checkpoint": ("load_pose_model", "save_pose_model", "read_card", "UnsafeCheckpointError"),
        ".model_card": ("ModelCard",),
        ".training.lightning_module": ("PoseLitModule",),
        ".training.datamodule": ("PoseDataModule",),
        ".studies.demo": ("run_demo",),
    },
)
