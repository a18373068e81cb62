"""Training: one Cov2Pose network per object, on Lightning.

Run layout (``trainer.out_dir``)::

    config.yaml                      the resolved config
    obj_000001/
        best.safetensors (+ .json)   lowest validation loss: weights + metadata (safe to load)
        last.safetensors (+ .json)   the latest validated state
        normalizer.json              translation normaliser of the training split
        checkpoints/last.ckpt        Lightning state for resuming (also written on Ctrl-C / SIGTERM)
        checkpoints/best.ckpt
        logs/version_N/              TensorBoard events and metrics.csv
        curves.png                   training curves
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.pytorch.utilities.exceptions import SIGTERMException

from cov2pose.engine.checkpoint import BEST_NAME, LAST_NAME, read_metadata, safe_torch_load, save_pose_model
from cov2pose.engine.config import check_backbone_name, dump_config, network_config
from cov2pose.engine.lightning_module import NonFiniteLossError, PoseLitModule


class TrainingInterrupted(RuntimeError):
    """Ctrl-C or SIGTERM stopped training; a resumable checkpoint was written."""


@dataclasses.dataclass
class TrainResult:
    obj_id: int
    run_dir: Path
    best: Path | None
    last: Path | None
    status: str  # "finished" | "interrupted" | "diverged"
    message: str = ""


def object_run_dir(cfg: dict[str, Any], obj_id: int) -> Path:
    return Path(cfg["trainer"]["out_dir"]) / f"obj_{int(obj_id):06d}"


# ------------------------------------------------------------------ callbacks
class SafeExport(pl.Callback):
    """After every validation: ``last.safetensors``; on a new lowest validation loss: ``best.safetensors``."""

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)
        self.best_loss = float("inf")

    def on_validation_end(self, trainer: pl.Trainer, module: PoseLitModule) -> None:
        if trainer.sanity_checking:
            return
        loss = trainer.callback_metrics.get("val/loss")
        if loss is None or not torch.isfinite(loss):
            return  # a non-finite validation never replaces a good checkpoint
        if not trainer.is_global_zero:
            return
        meta = module.export_metadata()
        save_pose_model(self.run_dir / LAST_NAME, module.model, meta)
        if float(loss) < self.best_loss:
            self.best_loss = float(loss)
            save_pose_model(self.run_dir / BEST_NAME, module.model, meta)

    def state_dict(self) -> dict[str, Any]:
        return {"best_loss": self.best_loss}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.best_loss = float(state_dict.get("best_loss", float("inf")))


class FaultHandler(pl.Callback):
    """Ctrl-C / SIGTERM: write ``checkpoints/last.ckpt`` so that ``trainer.resume=auto`` continues the run."""

    def __init__(self, ckpt_dir: Path):
        self.ckpt_dir = Path(ckpt_dir)
        self.saved: Path | None = None

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx) -> None:
        # Lightning checks for SIGTERM only at epoch ends when running in one process
        if getattr(trainer, "received_sigterm", False) and trainer.world_size == 1:
            raise SIGTERMException()

    def on_exception(self, trainer: pl.Trainer, module: PoseLitModule, exception: BaseException) -> None:
        if not isinstance(exception, (KeyboardInterrupt, SIGTERMException)):
            return  # a diverged run keeps its last good checkpoint untouched
        path = self.ckpt_dir / "last.ckpt"
        trainer.save_checkpoint(path)
        self.saved = path


# ------------------------------------------------------------------ training
def object_model_info(cfg: dict[str, Any], obj_id: int) -> dict[str, Any]:
    """Diameter, symmetry, bounding box and evaluation points of a BOP object (empty for camera poses)."""
    if cfg["data"]["kind"] != "bop":
        return {}
    from cov2pose.data.bop import object_model_info as bop_object_info

    return bop_object_info(cfg["data"]["root"], obj_id, cfg["data"]["name"])


def subsample_points(points: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    if len(points) <= count:
        return points
    return points[np.random.default_rng(seed).choice(len(points), count, replace=False)]


def check_resume_checkpoint(path: Path, obj_id: int) -> None:
    """Refuse an unsafe resume checkpoint, or one made for another object, before training starts."""
    safe_torch_load(path)
    meta = read_metadata(path)
    if int(meta.get("obj_id", obj_id)) != int(obj_id):
        raise ValueError(f"{path}: checkpoint made for object {meta.get('obj_id')}, not object {obj_id}")


def _resolve_resume(cfg: dict[str, Any], run_dir: Path) -> Path | None:
    resume = cfg["trainer"]["resume"]
    if resume in (None, False, ""):
        return None
    if resume == "auto":
        path = run_dir / "checkpoints" / "last.ckpt"
        return path if path.is_file() else None
    path = Path(resume)
    if not path.is_file():
        raise FileNotFoundError(f"trainer.resume={resume}: no such checkpoint file")
    return path


def _trainer_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    t = cfg["trainer"]
    accelerator = t["accelerator"]
    on_gpu = accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available())
    deterministic: bool | str = bool(t["deterministic"])
    if deterministic and on_gpu:
        deterministic = "warn"  # some CUDA kernels (eigh, index ops) have no deterministic variant
    strategy = t["strategy"]
    if strategy == "ddp" and not on_gpu:
        from lightning.pytorch.strategies import DDPStrategy

        strategy = DDPStrategy(process_group_backend="gloo")
    kwargs = dict(
        max_epochs=int(t["max_epochs"]),
        max_steps=int(t["max_steps"]),
        accelerator=accelerator,
        devices=t["devices"],
        num_nodes=int(t["num_nodes"]),
        strategy=strategy,
        precision=t["precision"],
        deterministic=deterministic,
        log_every_n_steps=int(t["log_every_n_steps"]),
        enable_progress_bar=bool(t["progress_bar"]),
        gradient_clip_val=cfg["optim"]["gradient_clip_val"],
        enable_model_summary=bool(t["progress_bar"]),
    )
    for key in ("limit_train_batches", "limit_val_batches"):
        if t[key] is not None:
            kwargs[key] = t[key]
    return kwargs


def train(cfg: dict[str, Any], callbacks: list[pl.Callback] | None = None) -> list[TrainResult]:
    """Train one model per object of ``cfg['data']['objects']``; stops at the first failure.

    ``callbacks``: extra Lightning callbacks for every object's trainer.
    """
    check_backbone_name(cfg["model"]["backbone"])
    root = cfg["data"]["root"]
    if root is None:
        raise ValueError("data.root is not set: pass data.root=/path/to/dataset on the command line")
    if not Path(root).is_dir():
        raise FileNotFoundError(f"data.root={root}: no such directory")
    out_dir = Path(cfg["trainer"]["out_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "config.yaml").write_text(dump_config(cfg))
    results = []
    for obj_id in cfg["data"]["objects"]:
        result = train_object(cfg, int(obj_id), callbacks)
        results.append(result)
        if result.status != "finished":
            break
    return results


def train_object(
    cfg: dict[str, Any], obj_id: int, extra_callbacks: list[pl.Callback] | None = None
) -> TrainResult:
    """Train the network of one object; returns where its checkpoints are and how the run ended."""
    from lightning.pytorch.callbacks import ModelCheckpoint, TQDMProgressBar
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    from cov2pose.engine.datamodule import PoseDataModule
    from cov2pose.models import build_model

    run_dir = object_run_dir(cfg, obj_id)
    ckpt_dir = run_dir / "checkpoints"
    resume = _resolve_resume(cfg, run_dir)
    if resume is None and any((run_dir / n).exists() for n in (BEST_NAME, LAST_NAME, "checkpoints")):
        raise FileExistsError(
            f"{run_dir} already holds a training run; pass trainer.resume=auto to continue it, or choose "
            "another trainer.out_dir (nothing was overwritten)"
        )
    if resume is not None:
        check_resume_checkpoint(resume, obj_id)

    pl.seed_everything(int(cfg["seed"]), workers=True, verbose=False)
    model = build_model(network_config(cfg["model"]))
    split = None
    if cfg["model"]["trainable_stages"] is not None:
        from cov2pose.engine.backbone_split import BackboneSplit

        split = BackboneSplit(model.backbone, int(cfg["model"]["trainable_stages"]))
        split.freeze_prefix()
    datamodule = PoseDataModule(
        cfg, obj_id, backbone=model.backbone, cache_dir=run_dir / "cache", split=split
    )
    info = object_model_info(cfg, obj_id)
    points = info.pop("points", None)
    if points is not None:
        points = subsample_points(points, int(cfg["data"]["eval_points"]), int(cfg["seed"]))
    metadata = {
        "obj_id": int(obj_id),
        "dataset": cfg["data"]["name"],
        "dataset_kind": cfg["data"]["kind"],
        "K": np.asarray(datamodule.info["K"]).tolist(),
        "image_size": datamodule.info["orig_size"],
        "input_size": list(cfg["model"]["input_size"]),
        "model_info": info,
        "train_size": len(datamodule.train_idx),
        "val_size": len(datamodule.val_idx),
    }
    module = PoseLitModule(
        model,
        cfg,
        datamodule.normalizer,
        points=points,
        diameter=info.get("diameter"),
        symmetric=bool(info.get("symmetric", False)),
        metadata=metadata,
        split=split,
    )
    run_dir.mkdir(parents=True, exist_ok=True)
    datamodule.normalizer.save(run_dir / "normalizer.json")

    faults = FaultHandler(ckpt_dir)
    callbacks: list[pl.Callback] = [
        ModelCheckpoint(
            dirpath=ckpt_dir,
            filename="best",
            monitor="val/loss",
            mode="min",
            save_top_k=1,
            save_last=True,
            auto_insert_metric_name=False,
        ),
        SafeExport(run_dir),
        faults,
        *(extra_callbacks or []),
    ]
    if cfg["trainer"]["progress_bar"]:
        callbacks.append(TQDMProgressBar(refresh_rate=1))
    loggers = [
        TensorBoardLogger(run_dir / "logs", name="tensorboard", default_hp_metric=False),
        CSVLogger(run_dir / "logs", name="csv"),
    ]
    trainer = pl.Trainer(
        callbacks=callbacks, logger=loggers, default_root_dir=str(run_dir), **_trainer_kwargs(cfg)
    )
    status, message = "finished", ""
    try:
        trainer.fit(
            module, datamodule=datamodule, ckpt_path=str(resume) if resume else None, weights_only=True
        )
    except NonFiniteLossError as exc:
        status, message = "diverged", str(exc)
    except (KeyboardInterrupt, SystemExit) as exc:
        if not trainer.interrupted and not isinstance(exc, SIGTERMException):
            raise
        status = "interrupted"
        message = (
            f"training of object {obj_id} interrupted at epoch {trainer.current_epoch}, "
            f"step {trainer.global_step}; resumable checkpoint: {faults.saved or ckpt_dir / 'last.ckpt'} "
            "(continue with trainer.resume=auto)"
        )
    best = run_dir / BEST_NAME
    last = run_dir / LAST_NAME
    if trainer.is_global_zero and status == "finished":
        _plot_curves(trainer, run_dir)
    return TrainResult(
        obj_id, run_dir, best if best.is_file() else None, last if last.is_file() else None, status, message
    )


def _plot_curves(trainer: pl.Trainer, run_dir: Path) -> None:
    from cov2pose.viz import plot_training_curves

    for logger in trainer.loggers:
        metrics = Path(logger.log_dir) / "metrics.csv"
        if metrics.is_file():
            try:
                plot_training_curves(metrics, run_dir / "curves.png", title=run_dir.name)
            except ValueError as exc:  # e.g. no step logged in a tiny run
                print(f"cov2pose: no training curves: {exc}", file=sys.stderr)
            return
