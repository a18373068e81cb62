"""Training: one Cov2Pose network per object, on Lightning.

Run layout (``trainer.out_dir``)::

    config.yaml                      the resolved config
    obj_000001/
        best.safetensors (+ .json)   lowest validation loss: weights + model card (safe to load)
        last.safetensors (+ .json)   the latest validated state
        normalizer.json              translation normaliser of the training split
        checkpoints/last.ckpt        Lightning state at the end of the last epoch: trainer.resume=auto
        checkpoints/best.ckpt
        checkpoints/interrupted.ckpt the state where Ctrl-C / SIGTERM stopped an epoch (never last.ckpt)
        logs/version_N/              TensorBoard events and metrics.csv
        curves.png                   training curves
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.fabric.plugins import TorchCheckpointIO
from lightning.pytorch.callbacks import Checkpoint, ModelCheckpoint
from lightning.pytorch.utilities.exceptions import SIGTERMException
from lightning.pytorch.utilities.warnings import PossibleUserWarning

from cov2pose._files import OutputDirRule, atomic_path
from cov2pose.engine.checkpoint import (
    BEST_NAME,
    LAST_NAME,
    load_lightning_checkpoint,
    read_card,
    save_pose_model,
)
from cov2pose.engine.config import Config, TrainerConfig, dump_config
from cov2pose.engine.model_card import ModelCard
from cov2pose.engine.training.lightning_module import NonFiniteLossError, PoseLitModule
from cov2pose.errors import UserError


class TrainingFailed(UserError, RuntimeError):
    """A training run ended without finishing (it diverged or was interrupted); the message says how."""


@dataclasses.dataclass
class TrainResult:
    obj_id: int
    run_dir: Path
    best: Path | None
    last: Path | None
    status: str  # "finished" | "interrupted" | "diverged"
    message: str = ""
    seconds: float = 0.0  # wall time of this object's training (the first object's includes feature caching)


def object_run_dir(cfg: Config, obj_id: int) -> Path:
    return Path(cfg.trainer.out_dir) / f"obj_{int(obj_id):06d}"


# ------------------------------------------------------------------ callbacks
class SafeExport(Checkpoint):
    """At each epoch's end, after ``checkpoints`` (the ModelCheckpoint that keeps ``best.ckpt``):
    ``last.safetensors``; ``best.safetensors`` when ``checkpoints`` has taken a new best validation loss
    since the last export; then ``checkpoints/last.ckpt``, so that the state a run resumes from is the end
    of its last epoch and holds this export (Lightning's own ``save_last`` writes only on a new best, and
    before this callback has run).

    A :class:`Checkpoint`, so that Lightning runs it after the ModelCheckpoint listed before it. Its state
    (in every .ckpt) is the best score it exported, so that a resumed run does not export a worse model.
    """

    def __init__(self, run_dir: Path, checkpoints: ModelCheckpoint):
        self.run_dir = Path(run_dir)
        self.checkpoints = checkpoints
        self.exported_best: float | None = None

    def on_train_epoch_end(self, trainer: pl.Trainer, module: pl.LightningModule) -> None:
        if not isinstance(module, PoseLitModule):
            raise TypeError(f"{type(self).__name__}: trains a PoseLitModule, got {type(module).__name__}")
        self.export(trainer, module)
        # every rank (it synchronises); the whole state, stated so that Lightning logs no default
        trainer.save_checkpoint(self.run_dir / "checkpoints" / LAST_CKPT, weights_only=False)

    def export(self, trainer: pl.Trainer, module: PoseLitModule) -> None:
        """The safetensors exports of this epoch (rank zero, a finite validation loss only)."""
        loss = trainer.callback_metrics.get("val/loss")
        if loss is None or not torch.isfinite(loss) or not trainer.is_global_zero:
            return  # a non-finite validation never replaces a good checkpoint
        card = module.model_card()
        save_pose_model(self.run_dir / LAST_NAME, module.model, card)
        best = self.checkpoints.best_model_score
        if best is not None and float(best) != self.exported_best:
            save_pose_model(self.run_dir / BEST_NAME, module.model, card)
            self.exported_best = float(best)

    def state_dict(self) -> dict[str, Any]:
        return {"exported_best": self.exported_best}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        # 0.1.0 stored the same number as "best_loss"
        best = state_dict.get("exported_best", state_dict.get("best_loss"))
        self.exported_best = None if best is None or not math.isfinite(best) else float(best)


LAST_CKPT = "last.ckpt"
INTERRUPTED_NAME = "interrupted.ckpt"


class FaultHandler(pl.Callback):
    """Ctrl-C / SIGTERM: write ``checkpoints/interrupted.ckpt``, the state where the epoch stopped.

    It never replaces ``last.ckpt``, the state at the end of the last whole epoch, from which
    ``trainer.resume=auto`` continues: the interrupted epoch is then trained again from its start, so a
    resumed run ends exactly as an uninterrupted one (a mid-epoch state would see the epoch's batches in
    another order).
    """

    def __init__(self, ckpt_dir: Path):
        self.ckpt_dir = Path(ckpt_dir)
        self.saved: Path | None = None

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx) -> None:
        # Lightning checks for SIGTERM only at epoch ends when running in one process
        if getattr(trainer, "received_sigterm", False) and trainer.world_size == 1:
            raise SIGTERMException()

    def on_exception(self, trainer: pl.Trainer, module: pl.LightningModule, exception: BaseException) -> None:
        if not isinstance(exception, (KeyboardInterrupt, SIGTERMException)):
            return  # a diverged run keeps its last good checkpoint untouched
        path = self.ckpt_dir / INTERRUPTED_NAME
        trainer.save_checkpoint(path, weights_only=False)
        self.saved = path


class EpochLog(pl.Callback):
    """Without a progress bar, one line per epoch on stderr (the log of a long unattended run):
    ``obj_000001 epoch 3/13 (45 s): train/loss 0.52, val/loss 0.61, val/rotation_error_deg 7.4, ...``."""

    KEYS = ("train/loss_epoch", "val/loss", "val/rotation_error_deg", "val/translation_error", "val/add_s")

    def __init__(self, run_name: str):
        self.run_name = run_name
        self.tic = time.perf_counter()

    def on_train_epoch_start(self, trainer, module) -> None:
        self.tic = time.perf_counter()

    def on_train_epoch_end(self, trainer, module) -> None:
        metrics = trainer.callback_metrics
        parts = [
            f"{key.removesuffix('_epoch')} {float(metrics[key]):.4g}" for key in self.KEYS if key in metrics
        ]
        seconds = time.perf_counter() - self.tic
        print(
            f"{self.run_name} epoch {trainer.current_epoch + 1}/{trainer.max_epochs} ({seconds:.0f} s): "
            + ", ".join(parts),
            file=sys.stderr,
            flush=True,
        )


def _callbacks(
    cfg: Config, run_dir: Path, extra: list[pl.Callback]
) -> tuple[list[pl.Callback], FaultHandler]:
    from lightning.pytorch.callbacks import LearningRateMonitor, TQDMProgressBar

    checkpoints = ModelCheckpoint(
        dirpath=run_dir / "checkpoints",
        filename="best",
        monitor="val/loss",
        mode="min",
        save_top_k=1,
        save_last=False,  # SafeExport writes last.ckpt after its exports, at every epoch's end
        auto_insert_metric_name=False,
    )
    faults = FaultHandler(run_dir / "checkpoints")
    callbacks = [checkpoints, SafeExport(run_dir, checkpoints), faults, LearningRateMonitor("epoch"), *extra]
    if cfg.trainer.progress_bar:
        callbacks.append(TQDMProgressBar(refresh_rate=1))
    else:
        callbacks.append(EpochLog(run_dir.name))
    return callbacks, faults


# ------------------------------------------------------------------ the pieces of one run
def subsample_points(points: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    if len(points) <= count:
        return points
    return points[np.random.default_rng(seed).choice(len(points), count, replace=False)]


def check_resume_checkpoint(path: Path, obj_id: int, model_section: dict | None = None) -> None:
    """Refuse an unsafe or corrupted resume checkpoint, one made for another object, or (``model_section``:
    the config's ``model`` section as a dict) one made with another network, before training."""
    load_lightning_checkpoint(path)
    card = read_card(path)
    if card.obj_id != int(obj_id):
        raise ValueError(f"{path}: checkpoint made for object {card.obj_id}, not object {obj_id}")
    stored = card.training_config.get("model")
    if model_section is not None and isinstance(stored, dict):
        stored, model_section = json.loads(json.dumps(stored)), json.loads(json.dumps(model_section))
        changed = sorted(k for k in set(stored) | set(model_section) if stored.get(k) != model_section.get(k))
        if changed:
            details = ", ".join(f"model.{k}: {stored.get(k)!r} -> {model_section.get(k)!r}" for k in changed)
            raise ValueError(
                f"{path}: cannot resume, the checkpoint's network differs from the config's ({details}); "
                "undo the change or train into another trainer.out_dir"
            )


def resume_checkpoint(cfg: Config, run_dir: Path, obj_id: int) -> Path | None:
    """The checkpoint to resume from (checked), or None for a new run; refuses to overwrite a run.

    ``auto``: the end of the last whole epoch (``checkpoints/last.ckpt``); a run stopped before its first
    epoch ended has none and starts again from the beginning.
    """
    resume: Path | None = None
    if cfg.trainer.resume == "auto":
        path = run_dir / "checkpoints" / LAST_CKPT
        resume = path if path.is_file() else None
        if resume is None and not any((run_dir / n).exists() for n in (BEST_NAME, LAST_NAME)):
            return None  # stopped before its first epoch ended: a new run in the same folder
    elif cfg.trainer.resume is not None:
        resume = Path(cfg.trainer.resume)
        if not resume.is_file():
            raise FileNotFoundError(f"trainer.resume={resume}: no such checkpoint file")
    if resume is None and any((run_dir / n).exists() for n in (BEST_NAME, LAST_NAME, "checkpoints")):
        raise FileExistsError(
            f"{run_dir} already holds a training run; pass trainer.resume=auto to continue it, or choose "
            "another trainer.out_dir (nothing was overwritten)"
        )
    if resume is not None:
        check_resume_checkpoint(resume, obj_id, cfg.to_dict()["model"])
    return resume


def build_network(cfg: Config):
    """(network, BackboneSplit or None) with the config's seed, from the model section."""
    from cov2pose.models import build_model

    pl.seed_everything(cfg.seed, workers=True, verbose=False)
    model = build_model(cfg.model.network())
    split = None
    if cfg.model.trainable_stages is not None:
        from cov2pose.engine.training.backbone_split import BackboneSplit

        split = BackboneSplit(model.backbone, cfg.model.trainable_stages)
        split.freeze_prefix()
    return model, split


def build_datamodule(cfg: Config, obj_id: int, model, split):
    from cov2pose.engine.training.datamodule import PoseDataModule

    return PoseDataModule(
        cfg.data,
        obj_id,
        model.backbone,
        input_size=cfg.model.input_size,
        batch_size=cfg.trainer.batch_size,
        seed=cfg.seed,
        progress=cfg.trainer.progress_bar,
        cache=feature_cache(cfg, model, split) if cfg.data.cache_features else None,
        split=split,
    )


def feature_cache(cfg: Config, model, split):
    """The FeatureCache of the frozen part of ``model`` (its prefix with a split, else the backbone), in
    ``data.cache_dir`` (default ``trainer.out_dir/feature_cache``, shared by the run's objects)."""
    from cov2pose.engine.training.feature_cache import FeatureCache

    backbone = model.backbone
    frozen = split.prefix_modules if split is not None else [backbone]
    key = {
        "architecture": backbone.architecture,
        "trainable_stages": cfg.model.trainable_stages,
        "input_size": list(cfg.model.input_size),
        "mean": list(backbone.mean),
        "std": list(backbone.std),
    }
    cache_dir = cfg.data.cache_dir or Path(cfg.trainer.out_dir) / "feature_cache"
    return FeatureCache(cache_dir, key, frozen)


def build_module(cfg: Config, obj_id: int, model, datamodule, split) -> PoseLitModule:
    """The LightningModule of one object: its validation points and the model card its checkpoints carry."""
    info: dict[str, Any] = {}
    if cfg.data.kind == "bop":
        from cov2pose.data.bop import object_model_info

        assert cfg.data.root is not None  # check_inputs refused a null data.root
        info = object_model_info(cfg.data.root, obj_id, cfg.data.name)
    points = info.pop("points", None)
    if points is not None:
        points = subsample_points(points, cfg.data.eval_points, cfg.seed)
    symmetries = info.pop("symmetries", None)
    card = ModelCard(
        obj_id=int(obj_id),
        model_config=model.config.to_dict(),
        normalizer=datamodule.normalizer.to_dict(),
        input_size=cfg.model.input_size,
        training_config=cfg.to_dict(),
        model_info=info,
        symmetries=symmetries,
        dataset=cfg.data.name,
        dataset_kind=cfg.data.kind,
        K=tuple(map(tuple, np.asarray(datamodule.info["K"], dtype=float).tolist())),
        image_size=tuple(datamodule.info["orig_size"]),
        train_size=len(datamodule.train_idx),
        val_size=len(datamodule.val_idx),
    )
    from cov2pose.models.heads import head_loss

    return PoseLitModule(
        model,
        cfg.optim,
        datamodule.normalizer,
        points=points,
        diameter=card.diameter,
        symmetric=card.symmetric,
        card=card,
        split=split,
        loss_kind=head_loss(cfg.loss.kind, cfg.model.head),
        loss_weight=cfg.loss.weight,
        translation_weight=cfg.loss.translation_weight,
        symmetries=symmetries,
    )


def trainer_options(trainer: TrainerConfig, gradient_clip_val: float | None) -> dict[str, Any]:
    """``pl.Trainer`` keyword arguments of the trainer section."""
    on_gpu = trainer.accelerator in ("gpu", "cuda") or (
        trainer.accelerator == "auto" and torch.cuda.is_available()
    )
    # some CUDA kernels (eigh, index ops) have no deterministic variant: warn there instead of failing
    deterministic: bool | str = "warn" if trainer.deterministic and on_gpu else trainer.deterministic
    strategy: Any = trainer.strategy
    if strategy == "ddp" and not on_gpu:
        from lightning.pytorch.strategies import DDPStrategy

        strategy = DDPStrategy(process_group_backend="gloo")
    same = (
        "max_epochs",
        "max_steps",
        "accelerator",
        "devices",
        "num_nodes",
        "precision",
        "log_every_n_steps",
    )
    options = {name: getattr(trainer, name) for name in same}
    for name in ("limit_train_batches", "limit_val_batches"):  # None: Lightning's default, all batches
        if getattr(trainer, name) is not None:
            options[name] = getattr(trainer, name)
    options.update(strategy=strategy, deterministic=deterministic, gradient_clip_val=gradient_clip_val)
    options.update(enable_progress_bar=trainer.progress_bar, enable_model_summary=trainer.progress_bar)
    return options


def _fit(
    trainer: pl.Trainer, module, datamodule, resume: Path | None, faults: FaultHandler
) -> tuple[str, str]:
    """Run ``trainer.fit``; (status, message) of how it ended."""
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_EVAL_MODE_WARNING, category=PossibleUserWarning)
            if resume:  # the run's own checkpoints are what it resumes from
                warnings.filterwarnings("ignore", message=_RESUME_FOLDER_WARNING)
            trainer.fit(
                module, datamodule=datamodule, ckpt_path=str(resume) if resume else None, weights_only=True
            )
    except NonFiniteLossError as exc:
        return "diverged", str(exc)
    except (KeyboardInterrupt, SystemExit) as exc:
        if not trainer.interrupted and not isinstance(exc, SIGTERMException):
            raise
        obj_id, last = module.card.obj_id, faults.ckpt_dir / LAST_CKPT
        # epochs counted from 1, as the epoch log counts them: the end of epoch E is current_epoch E
        again = (
            f"continues from the end of epoch {trainer.current_epoch} ({last})"
            if last.is_file()
            else ("starts again from the beginning")
        )
        return "interrupted", (
            f"training of object {obj_id} interrupted in epoch {trainer.current_epoch + 1}/"
            f"{trainer.max_epochs}, step {trainer.global_step} (state saved to {faults.saved}); "
            f"trainer.resume=auto {again}, which ends as an uninterrupted run would"
        )
    return "finished", ""


# ------------------------------------------------------------------ training
def _is_training_run(folder: Path) -> bool:
    """A trainer.out_dir written before the output marker existed: config.yaml and an object's run."""
    return (folder / "config.yaml").is_file() and any(
        (run / "normalizer.json").is_file() for run in folder.glob("obj_*")
    )


_OUT_DIR: OutputDirRule = {"legacy": _is_training_run, "what": "trainer.out_dir"}


def check_inputs(cfg: Config, objects=None) -> None:
    """What can be checked before any file is read or written: the data root, the objects (BOP: in
    models_info.json), the accelerator, and that trainer.out_dir is new, empty or a training output."""
    from cov2pose._files import check_output_dir
    from cov2pose.engine.training.datamodule import check_data_root
    from cov2pose.engine.training.device import check_accelerator, check_cpu_devices

    root = check_data_root(cfg.data.root)
    check_accelerator(cfg.trainer.accelerator)
    check_cpu_devices(cfg.trainer.accelerator, cfg.trainer.devices)
    check_output_dir(cfg.trainer.out_dir, "train", **_OUT_DIR)
    if cfg.data.kind == "bop":
        from cov2pose.data.bop import load_models_info

        infos = load_models_info(root)
        missing = [obj for obj in (cfg.data.objects if objects is None else objects) if obj not in infos]
        if missing:
            raise ValueError(
                f"data.objects: {cfg.data.root} has no object {', '.join(map(str, missing))} in "
                f"models_info.json (objects: {sorted(infos)})"
            )


def claim_out_dir(cfg: Config) -> Path:
    """Mark trainer.out_dir as a training output and write its config.yaml (the write rule of _files)."""
    from cov2pose._files import claim_output_dir, write_text_atomic

    out_dir = claim_output_dir(cfg.trainer.out_dir, "train", **_OUT_DIR)
    write_text_atomic(out_dir / "config.yaml", dump_config(cfg))
    return out_dir


def train(cfg: Config, callbacks: list[pl.Callback] | None = None) -> list[TrainResult]:
    """Train one model per object of ``cfg.data.objects``; stops at the first failure.

    ``callbacks``: extra Lightning callbacks for every object's trainer.
    """
    check_inputs(cfg)
    results = []
    fresh = not Path(cfg.trainer.out_dir).exists()
    try:
        for obj_id in cfg.data.objects:
            tic = time.perf_counter()
            result = train_object(cfg, obj_id, callbacks)
            result.seconds = time.perf_counter() - tic
            results.append(result)
            if result.status != "finished":
                break
    except Exception:  # a failed run into a new folder that finished nothing leaves no folder (docs/FILES.md)
        if fresh and not any(r.status == "finished" for r in results):
            shutil.rmtree(cfg.trainer.out_dir, ignore_errors=True)
        raise
    return results


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning's checkpoint writer, writing to a temporary file beside the target, synced to disk, then
    renamed over it: a failed write (a full disk) keeps the previous checkpoint whole. Lightning's own
    writes a temporary file in the system temp folder and moves it, which across filesystems truncates the
    target before the new bytes are in."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options: Any | None = None) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__}.save_checkpoint: storage_options are not supported")
        with atomic_path(path) as tmp, open(tmp, "wb") as file:
            torch.save(checkpoint, file)
            file.flush()
            os.fsync(file.fileno())


# Lightning's notices that are intended here: the frozen backbone prefix is in eval mode on purpose, a
# resumed run's checkpoint folder holds its own checkpoints, and the logger advertisement says nothing
_EVAL_MODE_WARNING = r"Found \d+ module\(s\) in eval mode at the start of training"
_RESUME_FOLDER_WARNING = r"Checkpoint directory .* exists and is not empty"


class _DropLitLoggerTip(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return "try installing [litlogger]" not in record.getMessage()


def _quiet_lightning_notices() -> None:
    rank_zero_log = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    if not any(isinstance(f, _DropLitLoggerTip) for f in rank_zero_log.filters):
        rank_zero_log.addFilter(_DropLitLoggerTip())


def build_trainer(cfg: Config, run_dir: Path, extra: list[pl.Callback]) -> tuple[pl.Trainer, FaultHandler]:
    """The Lightning Trainer of one object's run (nothing is written yet); a setting Lightning refuses
    (devices, strategy, precision) is a ValueError naming the trainer section."""
    from lightning.fabric.utilities.exceptions import MisconfigurationException
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    callbacks, faults = _callbacks(cfg, run_dir, extra)
    loggers = [
        TensorBoardLogger(run_dir / "logs", name="tensorboard", default_hp_metric=False),
        CSVLogger(run_dir / "logs", name="csv"),
    ]
    options = trainer_options(cfg.trainer, cfg.optim.gradient_clip_val)
    _quiet_lightning_notices()
    try:
        trainer = pl.Trainer(
            callbacks=callbacks,
            logger=loggers,
            default_root_dir=str(run_dir),
            plugins=[AtomicCheckpointIO()],
            **options,
        )
    except MisconfigurationException as exc:
        raise ValueError(f"trainer: {exc}") from exc
    return trainer, faults


def train_object(cfg: Config, obj_id: int, extra_callbacks: list[pl.Callback] | None = None) -> TrainResult:
    """Train the network of one object; returns where its checkpoints are and how the run ended."""
    check_inputs(cfg, [obj_id])
    run_dir = object_run_dir(cfg, obj_id)
    resume = resume_checkpoint(cfg, run_dir, obj_id)
    model, split = build_network(cfg)
    datamodule = build_datamodule(cfg, obj_id, model, split)
    module = build_module(cfg, obj_id, model, datamodule, split)
    trainer, faults = build_trainer(cfg, run_dir, list(extra_callbacks or []))
    claim_out_dir(cfg)  # the inputs are valid: only now is anything written
    run_dir.mkdir(parents=True, exist_ok=True)
    datamodule.normalizer.save(run_dir / "normalizer.json")
    status, message = _fit(trainer, module, datamodule, resume, faults)
    if trainer.is_global_zero and status == "finished":
        _plot_curves(trainer, run_dir)
    best, last = run_dir / BEST_NAME, run_dir / LAST_NAME
    return TrainResult(
        obj_id, run_dir, best if best.is_file() else None, last if last.is_file() else None, status, message
    )


def logged_versions(log_dir: Path) -> list[Path]:
    """The ``metrics.csv`` of ``log_dir`` (``.../version_N``) and of the versions before it, oldest first:
    a run resumed k times logged k + 1 versions, and its curves need them all."""

    def number(folder: Path) -> int:
        suffix = folder.name.removeprefix("version_")
        return int(suffix) if suffix.isdigit() else -1

    current = number(log_dir)
    versions = [v for v in log_dir.parent.glob("version_*") if 0 <= number(v) <= current]
    return [v / "metrics.csv" for v in sorted(versions, key=number) if (v / "metrics.csv").is_file()]


def _plot_curves(trainer: pl.Trainer, run_dir: Path) -> None:
    from cov2pose.viz import plot_training_curves

    for logger in trainer.loggers:
        if logger.log_dir is None:  # a logger that writes no files
            continue
        if (Path(logger.log_dir) / "metrics.csv").is_file():
            try:
                plot_training_curves(
                    logged_versions(Path(logger.log_dir)), run_dir / "curves.png", title=run_dir.name
                )
            except ValueError as exc:  # e.g. no step logged in a tiny run
                print(f"cov2pose: no training curves: {exc}", file=sys.stderr)
            return
