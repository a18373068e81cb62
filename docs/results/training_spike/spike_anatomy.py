"""Per sample of a spike's batch (replay_epoch.py's spike.pt): its loss, the gradient norm its loss alone
gives the SPD head's BiMap weights, the decoded 6D pair (|u| and the part of v orthogonal to u), diag L and
the eigenvalues of the head's SPD(4) output; one JSON line per sample, largest gradient first.

    OMP_NUM_THREADS=1 PYTHONPATH=src python docs/results/training_spike/spike_anatomy.py OUT/spike.pt \
        --data DIR/data --cache DIR/run/feature_cache > spike_anatomy.jsonl
"""

from __future__ import annotations

import json

import torch
from common import duck_config, parse

from cov2pose.engine.training.run import build_datamodule, build_module, build_network


def sample_row(module, out, target, i: int, bimaps) -> dict:
    one = {k: v[i : i + 1] for k, v in out.items() if torch.is_tensor(v)}
    parts = module.loss(one, {k: v[i : i + 1] for k, v in target.items()}, module._loss_options())
    batch_size = len(target["R"])  # the batch loss is a mean: each sample's share of its gradient
    grads = torch.autograd.grad(parts["loss"] / batch_size, bimaps, retain_graph=True)
    spd = out["spd"][i].detach()
    u, v = out["u"][i].detach().double(), out["v"][i].detach().double()
    v_perp = v - (v @ u) / (u @ u) * u
    return {
        "sample": i,
        "loss": round(float(parts["loss"].detach()), 3),
        "rotation_rad": round(float(parts["rotation"].detach()), 3),
        "bimap_grad_norm": round(float(torch.stack([g.norm() for g in grads]).norm()), 3),
        "u_norm": round(float(u.norm()), 4),
        "v_perp_norm": round(float(v_perp.norm()), 4),
        "diag_L": [round(float(x), 3) for x in torch.diagonal(torch.linalg.cholesky(spd))],
        "eig_S": [float(f"{x:.3g}") for x in torch.linalg.eigvalsh(spd)],
    }


def main() -> None:
    args = parse(__doc__.splitlines()[0], {"spike": "replay_epoch.py's spike.pt"})
    cfg = duck_config(args)
    model, split = build_network(cfg)
    datamodule = build_datamodule(cfg, 1, model, split)
    module = build_module(cfg, 1, model, datamodule, split)
    saved = torch.load(args.spike, weights_only=True)
    module.load_state_dict(saved["state"], strict=False)
    batch = saved["batch"]
    module.train()  # as in the training step: batch statistics in the trainable stages
    split.freeze_prefix()
    out = module(batch)
    target = {"R": batch["R"].float(), "t": batch["t"].float()}
    bimaps = [p for n, p in module.named_parameters() if "bimap" in n]
    rows = [sample_row(module, out, target, i, bimaps) for i in range(len(target["R"]))]
    for row in sorted(rows, key=lambda r: -r["bimap_grad_norm"]):
        print(json.dumps(row))


if __name__ == "__main__":
    main()
