"""cov2pose.engine: training on Lightning, evaluation, prediction, safe checkpoints, the CPU demo.

    load_config(path_or_name, overrides)      YAML config over the paper's defaults, dotted overrides
    train(cfg)                                one model per object; best/last .safetensors + resumable .ckpt
    evaluate(checkpoint, data_root, out_dir)  results.csv, metrics.json, report.md, vis/
    predict(checkpoint, images, out_csv)      poses for images without ground truth
    load_pose_model(path)                     (network, metadata) from a checkpoint, without running pickles
    run_demo(out, quick)                      synthesise, train, evaluate on a CPU

Names are imported on first use, so ``import cov2pose.engine`` stays cheap.
"""

from __future__ import annotations

from cov2pose._lazy import lazy_exports

_LAZY = {
    "load_config": "cov2pose.engine.config",
    "train": "cov2pose.engine.training",
    "train_object": "cov2pose.engine.training",
    "evaluate": "cov2pose.engine.evaluation",
    "predict": "cov2pose.engine.prediction",
    "PosePredictor": "cov2pose.engine.prediction",
    "load_pose_model": "cov2pose.engine.checkpoint",
    "save_pose_model": "cov2pose.engine.checkpoint",
    "read_metadata": "cov2pose.engine.checkpoint",
    "UnsafeCheckpointError": "cov2pose.engine.checkpoint",
    "PoseLitModule": "cov2pose.engine.lightning_module",
    "PoseDataModule": "cov2pose.engine.datamodule",
    "run_demo": "cov2pose.engine.demo",
}

__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
