"""Is a checkpoint's bad validation BatchNorm's? Mean rotation (deg) / translation (mm) error of a benchmark
checkpoint on its validation split with the running statistics (eval mode), with batch statistics, and with
statistics recomputed over 100 training batches; and on 40 training batches in eval mode.

    OMP_NUM_THREADS=1 PYTHONPATH=src python docs/results/training_spike/batchnorm_check.py CKPT \
        --data DIR/data --cache DIR/run/feature_cache
"""

from __future__ import annotations

import json

import torch
from common import duck_config, parse

from cov2pose.engine.checkpoint import load_lightning_checkpoint
from cov2pose.engine.training.run import build_datamodule, build_module, build_network
from cov2pose.pose import geodesic_distance


def errors(module, loader, batch_statistics: bool = False, limit: int | None = None) -> list[float]:
    module.eval()
    norms = [m for m in module.model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    for m in norms if batch_statistics else []:
        m.train()
    rotation = translation = count = 0.0
    with torch.no_grad():
        for i, batch in enumerate(loader):
            if limit is not None and i >= limit:
                break
            out = module(batch)
            rotation += torch.rad2deg(geodesic_distance(out["R"].double(), batch["R"].double())).sum().item()
            t = module.denormalize(out["t"]).double()
            translation += (t - batch["t"].double()).norm(dim=-1).sum().item()
            count += len(batch["R"])
    return [round(rotation / count, 2), round(translation / count, 2)]


def recompute_statistics(module, loader, batches: int = 100) -> None:
    norms = [m for m in module.model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # a cumulative average over the batches below
    module.eval()
    for m in norms:
        m.train()
    with torch.no_grad():
        for _, batch in zip(range(batches), loader, strict=False):
            module(batch)


def main() -> None:
    args = parse(__doc__.splitlines()[0], {"checkpoint": "a benchmark run's .ckpt"})
    cfg = duck_config(args)
    model, split = build_network(cfg)
    datamodule = build_datamodule(cfg, 1, model, split)
    datamodule.setup("fit")
    module = build_module(cfg, 1, model, datamodule, split)
    checkpoint = load_lightning_checkpoint(args.checkpoint)
    module.load_state_dict(checkpoint["state_dict"], strict=False)
    val, train = datamodule.val_dataloader(), datamodule.train_dataloader()
    result = {"checkpoint": args.checkpoint, "epoch": checkpoint.get("epoch")}
    result["val_running_statistics"] = errors(module, val)
    result["train_running_statistics"] = errors(module, train, limit=40)
    result["val_batch_statistics"] = errors(module, val, batch_statistics=True)
    recompute_statistics(module, train)
    result["val_recomputed_statistics"] = errors(module, val)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
