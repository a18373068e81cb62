"""Replay epochs of a benchmark run from one of its checkpoints, recording every step's loss, gradient norm
(before any clipping; all parameters and the SPD head's) and batch size to OUT/steps.jsonl; a step whose
gradient norm exceeds --spike saves the parameters and the batch before that step to OUT/spike.pt.

    OMP_NUM_THREADS=2 PYTHONPATH=src python docs/results/training_spike/replay_epoch.py \
        RUN/obj_000001/checkpoints/last.ckpt RUN OUT --stop-after 3 \
        --data DIR/data --cache DIR/run/feature_cache
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import lightning.pytorch as pl
import torch
from common import duck_config, parse

from cov2pose.engine.training.run import train_object


class StepLog(pl.Callback):
    def __init__(self, out: Path, stop_after: int, spike: float):
        self.out, self.stop_after, self.spike = out, stop_after, spike
        self.file = open(out / "steps.jsonl", "w")

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        self.batch = batch

    def on_before_optimizer_step(self, trainer, module, optimizer):
        norms = {
            n: p.grad.detach().double().norm() for n, p in module.named_parameters() if p.grad is not None
        }
        self.norm = float(torch.stack(list(norms.values())).norm())
        self.head = float(torch.stack([g for n, g in norms.items() if ".head." in n]).norm())
        if self.norm > self.spike:
            top = sorted(norms.items(), key=lambda kv: -float(kv[1]))[:8]
            print("spike at step", trainer.global_step, [(n, round(float(g), 2)) for n, g in top], flush=True)
            torch.save({"state": module.state_dict(), "batch": self.batch}, self.out / "spike.pt")

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        record = {
            "step": trainer.global_step,
            "epoch": trainer.current_epoch,
            "batch": batch_idx,
            "size": len(batch["R"]),
            "loss": float(outputs["loss"]),
            "grad_norm": self.norm,
            "head_grad_norm": self.head,
        }
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()

    def on_train_epoch_end(self, trainer, module):
        if trainer.current_epoch >= self.stop_after:
            trainer.should_stop = True


def main() -> None:
    args = parse(
        __doc__.splitlines()[0],
        {
            "checkpoint": "the .ckpt to start from (a run's checkpoints/last.ckpt)",
            "run": "the run folder it belongs to (its .cov2pose.json marker is copied)",
            "out": "a new folder for the replay",
        },
        stop_after={"type": int, "required": True, "help": "the last epoch (0-based) to replay"},
        spike={"type": float, "default": 20.0, "help": "gradient norm that saves spike.pt"},
    )
    out = Path(args.out)
    (out / "obj_000001" / "checkpoints").mkdir(parents=True)
    shutil.copy(Path(args.run) / ".cov2pose.json", out / ".cov2pose.json")
    shutil.copy(args.checkpoint, out / "obj_000001" / "checkpoints" / "last.ckpt")
    cfg = duck_config(args, f"trainer.out_dir={out}", "trainer.resume=auto", "trainer.progress_bar=false")
    train_object(cfg, 1, [StepLog(out, args.stop_after, args.spike)])


if __name__ == "__main__":
    main()
