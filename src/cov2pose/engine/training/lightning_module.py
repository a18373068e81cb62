"""The LightningModule that trains one Cov2Pose network for one object: step logic and optimizers only.

Batches are dicts (see :mod:`cov2pose.engine.training.datamodule`): ``image`` (B, 3, H, W) or, with
cached backbone features, ``features``; ``R`` (B, 3, 3); ``t`` (B, 3) in the dataset's unit (mm for BOP). The
network predicts a normalised translation; the module normalises the targets with the normaliser fitted on the
training split and de-normalises predictions for the metrics. Checkpoint files, learning-rate logging and
fault handling are callbacks (:mod:`cov2pose.engine.training.run`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import lightning.pytorch as pl
import torch

from cov2pose.engine.config import OptimConfig
from cov2pose.engine.model_card import ModelCard
from cov2pose.models.network import Cov2Pose
from cov2pose.pose import (
    LossOptions,
    TranslationNormalizer,
    add_distances,
    symmetric_geodesic_distance,
    symmetry_tensors,
    training_loss,
)


class NonFiniteLossError(RuntimeError):
    """The training loss became NaN or Inf; the run stops and keeps its last good checkpoint."""


def forward_pose(model: Cov2Pose, batch: dict[str, Any], split=None) -> dict[str, torch.Tensor]:
    """The network's output dict for a batch of images, or of cached features.

    Cached features are the backbone's output, or with a :class:`BackboneSplit` its frozen prefix's output.
    """
    if "features" in batch:
        features = batch["features"]
        if split is not None:
            features = split.suffix(features)
        return model.head(features)
    return model(batch["image"])


def warmup_cosine(total_steps: int, warmup_fraction: float):
    """Learning-rate factor of step s: linear from 0 to 1 over the warm-up, then (1 + cos(pi x)) / 2 with x
    going from 0 to 1 by the last of ``total_steps`` steps."""
    warmup = int(round(warmup_fraction * total_steps))

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / (warmup + 1)
        progress = min(1.0, (step - warmup) / max(1, total_steps - 1 - warmup))
        return 0.5 * (1.0 + math.cos(math.pi * progress))

    return factor


class PoseLitModule(pl.LightningModule):
    """Training, validation (loss parts, ADD(-S), rotation / translation errors) and optimizers.

    Args:
        model: a Cov2Pose network (``forward(images)``, ``head(features)`` -> head dict, ``reeig_layers``).
        optim: the config's optim section.
        normalizer: fitted :class:`TranslationNormalizer` of the training split.
        points: (P, 3) model points for ADD(-S) in validation, or None (no ADD(-S), e.g. camera poses).
        diameter: the object diameter (same unit as t), needed with ``points``.
        symmetric: use ADD-S instead of ADD.
        loss_kind: the training loss, a ``cov2pose.pose.LOSSES`` key (``cov2pose.models.heads.head_loss`` maps
            the config's ``loss.kind`` and head to it).
        loss_weight: lambda of eq. 10, the weight of the 6D regulariser (the config's ``loss.weight``).
        translation_weight: the factor of eq. 10's translation term (``loss.translation_weight``).
        symmetries: the object's symmetry rotations ``{"discrete": [3 x 3], "axis": [3] or None}`` (for
            ``loss_kind="symmetric"``).
        card: the :class:`ModelCard` of the run (network, object, data, config); with the normaliser and
            the training state filled in (:meth:`model_card`), it goes into every ``.ckpt`` and export.
        split: a BackboneSplit (its prefix is frozen at every epoch start), or None.
    """

    points: torch.Tensor | None  # buffers (None: not registered), set in __init__
    symmetry_rotations: torch.Tensor | None
    symmetry_axis: torch.Tensor | None

    def __init__(
        self,
        model: Cov2Pose,
        optim: OptimConfig,
        normalizer: TranslationNormalizer,
        points: torch.Tensor | None = None,
        diameter: float | None = None,
        symmetric: bool = False,
        card: ModelCard | None = None,
        split=None,
        loss_kind: str = "pose",
        symmetries: dict[str, Any] | None = None,
        loss_weight: float = 1e-3,
        translation_weight: float = 1.0,
    ):
        super().__init__()
        self.model = model
        self.split = split
        self.optim = optim
        self.normalizer = normalizer
        if points is not None:
            self.register_buffer("points", torch.as_tensor(points, dtype=torch.float32), persistent=False)
        else:
            self.points = None
        self.diameter = None if diameter is None else float(diameter)
        self.symmetric = bool(symmetric)
        self.card = card
        self.loss_kind = loss_kind
        self.loss = training_loss(loss_kind)
        self.loss_weight = float(loss_weight)
        self.translation_weight = float(translation_weight)
        discrete, axis = symmetry_tensors(symmetries)
        self.register_buffer("symmetry_rotations", discrete, persistent=False)
        self.register_buffer("symmetry_axis", axis, persistent=False)  # None: no continuous symmetry

    # ----------------------------------------------------------------- steps
    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        return forward_pose(self.model, batch, self.split)

    def denormalize(self, t_norm: torch.Tensor) -> torch.Tensor:
        return self.normalizer.denormalize(t_norm.float())

    def _loss(self, batch: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        out = self(batch)
        target = {"R": batch["R"].float(), "t": batch["t"].float()}
        return out, self.loss(out, target, self._loss_options())

    def _loss_options(self) -> LossOptions:
        """Built per step from the buffers, which follow the module to its device."""
        return LossOptions(
            normalizer=self.normalizer,
            weight=self.loss_weight,
            translation_weight=self.translation_weight,
            symmetry_rotations=self.symmetry_rotations,
            symmetry_axis=self.symmetry_axis,
            points=self.points,
            diameter=self.diameter,
            symmetric=self.symmetric,
        )

    def _log_parts(self, stage: str, parts: dict[str, torch.Tensor], batch_size: int, **options) -> None:
        """``<stage>/loss`` (also on the progress bar) and the loss's other parts."""
        values = {f"{stage}/{name}": value.detach().float() for name, value in parts.items()}
        self.log(
            f"{stage}/loss", values.pop(f"{stage}/loss"), batch_size=batch_size, prog_bar=True, **options
        )
        self.log_dict(values, batch_size=batch_size, **options)

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        try:
            _, parts = self._loss(batch)
        except ValueError as exc:
            # the SPD layers refuse NaN/Inf input; when the weights went non-finite that is divergence
            if not all(torch.isfinite(p).all() for p in self.model.parameters() if p.is_floating_point()):
                raise NonFiniteLossError(
                    f"the network's weights became NaN/Inf at epoch {self._epoch_or_zero()}, step "
                    f"{self._step_or_zero()} ({exc}); stopping. The checkpoints written before this step are "
                    "kept. Try a lower optim.lr / optim.stiefel_lr or optim.gradient_clip_val."
                ) from exc
            raise
        self._stop_if_not_finite(parts["loss"])
        batch_size = len(batch["R"])
        self._log_parts("train", parts, batch_size, on_step=True, on_epoch=True, sync_dist=False)
        lifted = {f"reeig/lifted_{i}": r.last_lifted_fraction for i, r in enumerate(self.model.reeig_layers)}
        self.log_dict(lifted, batch_size=batch_size, on_step=True, on_epoch=False)
        return parts["loss"]

    def on_before_optimizer_step(self, optimizer) -> None:
        """``train/grad_norm`` (epoch mean) and ``train/grad_norm_max`` of the total gradient norm before any
        clipping: one step's spike, which a plain Riemannian step takes in full, shows in the maximum."""
        grads = [p.grad for p in self.model.parameters() if p.grad is not None]
        if not grads:
            return
        norm = torch.nn.utils.get_total_norm(grads).detach().float()
        # batch_size=1: a plain mean over the epoch's steps, not one weighted by batch size
        self.log("train/grad_norm", norm, on_step=False, on_epoch=True, reduce_fx="mean", batch_size=1)
        self.log("train/grad_norm_max", norm, on_step=False, on_epoch=True, reduce_fx="max", batch_size=1)

    def _stop_if_not_finite(self, loss: torch.Tensor) -> None:
        bad = torch.tensor(0.0 if torch.isfinite(loss.detach()).all() else 1.0, device=loss.device)
        if self._trainer is not None and self.trainer.world_size > 1:
            # every rank must stop together, or the others would wait for it forever
            bad = self.trainer.strategy.reduce(bad, reduce_op="sum")
        if float(bad) > 0:
            raise NonFiniteLossError(
                f"training loss became {loss.detach().float().item()} at epoch {self._epoch_or_zero()}, "
                f"step {self._step_or_zero()}; stopping. The checkpoints written before this step are kept. "
                "Try a lower optim.lr / optim.stiefel_lr, optim.gradient_clip_val, or "
                "model.head_dtype=float64."
            )

    def _epoch_or_zero(self) -> int:
        return int(self.current_epoch) if self._trainer is not None else 0

    def _step_or_zero(self) -> int:
        return int(self.global_step) if self._trainer is not None else 0

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        out, parts = self._loss(batch)
        batch_size = len(batch["R"])
        self._log_parts("val", parts, batch_size, on_epoch=True, sync_dist=True)
        R_gt, t_gt = batch["R"].float(), batch["t"].float()
        R_pred, t_pred = out["R"].float(), self.denormalize(out["t"])
        errors = {
            # up to the object's symmetries (models_info.json), the plain geodesic angle without any
            "val/rotation_error_deg": torch.rad2deg(
                symmetric_geodesic_distance(R_pred, R_gt, self.symmetry_rotations, self.symmetry_axis)
            ).mean(),
            "val/translation_error": (t_pred - t_gt).norm(dim=-1).mean(),
        }
        self.log_dict(errors, batch_size=batch_size, on_epoch=True, sync_dist=True)
        if self.points is not None and self.diameter:
            distances = add_distances(R_pred, t_pred, R_gt, t_gt, self.points, self.symmetric)
            correct = (distances < 0.1 * self.diameter).float()
            self.log(
                "val/add_s", correct.mean() * 100.0, batch_size=batch_size, prog_bar=True, sync_dist=True
            )

    # ------------------------------------------------------------ optimizers
    def configure_optimizers(self):
        from cov2pose.spd import MixedOptimizer

        params = [p for p in self.model.parameters() if p.requires_grad]
        if not params:
            raise ValueError("the network has no trainable parameter (frozen backbone and head?)")
        optimizer = MixedOptimizer(
            params,
            lr=self.optim.lr,
            stiefel_lr=self.optim.stiefel_lr,
            weight_decay=self.optim.weight_decay,
            stiefel_method=self.optim.stiefel_method,
        )
        for group in optimizer.param_groups:  # LearningRateMonitor logs lr/<name>
            group["name"] = "stiefel" if group["stiefel"] else "euclidean"
        if self.optim.schedule == "cosine":
            total = max(1, int(self.trainer.estimated_stepping_batches))
            factor = warmup_cosine(total, self.optim.warmup_fraction)
            scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
            return {
                "optimizer": optimizer,
                "lr_scheduler": {"scheduler": scheduler, "interval": "step", "name": "lr"},
            }
        plateau = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, mode="min", factor=self.optim.plateau_factor, patience=self.optim.plateau_patience
        )
        return {
            "optimizer": optimizer,
            "lr_scheduler": {
                "scheduler": plateau,
                "monitor": "val/loss",
                "interval": "epoch",
                "name": "lr",
            },
        }

    def on_train_epoch_start(self) -> None:
        if self.split is not None:
            self.split.freeze_prefix()  # Lightning put every module in train mode

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        from cov2pose.engine.checkpoint import DIGEST_KEY, METADATA_KEY, lightning_checkpoint_digest

        if self.card is not None:
            checkpoint[METADATA_KEY] = self.model_card().to_dict()
        checkpoint[DIGEST_KEY] = lightning_checkpoint_digest(checkpoint)  # checked at load

    def model_card(self) -> ModelCard:
        """The run's card with the normaliser and the training state (epoch, step, finite metrics) of now."""
        if self.card is None:
            raise ValueError("PoseLitModule: built without a model card; pass card=ModelCard(...)")
        metrics: dict[str, float] = {}
        if self._trainer is not None:
            for key, tensor in self.trainer.callback_metrics.items():
                value = float(tensor)
                if math.isfinite(value):
                    metrics[key] = value
        return dataclasses.replace(
            self.card,
            normalizer=self.normalizer.to_dict(),
            epoch=self._epoch_or_zero(),
            global_step=self._step_or_zero(),
            metrics=metrics,
        )
