"""What differs between seeds before the first step: the spatial covariance reaching the SPD head, the
head's initial output and its initial pose error, per seed (issue 16 section 2, cheap diagnostics).

    OMP_NUM_THREADS=1 PYTHONPATH=src python docs/results/seed_spread/init_diagnostics.py \
        --data /tmp/ss/study/data --cache /tmp/ss/study/feature_cache --seeds 0 1 2 [KEY=VALUE ...]

Uses the ablation study's rendered data and feature cache (run_variants.py makes them); prints one JSON
line per seed: over the first 256 training samples, Sigma's mean eigenvalue (trace / N), its largest
eigenvalue's share of the trace, the share of Sigma's top eigenvector captured by the head's product frame
W (N x 4), the initial S = W^T Sigma W's diagonal (log10), the initial normalised translation vs the
target's range, the initial rotation error, and the loss parts.
"""

from __future__ import annotations

import argparse
import json

import torch

from cov2pose.engine.config import load_config
from cov2pose.engine.training.run import build_datamodule, build_network
from cov2pose.pose import geodesic_distance


def head_frame(head) -> torch.Tensor:
    """The product of the BiMap weights, (N, 4): with ReEig idle the head is S = W^T Sigma W."""
    frame = None
    for bimap in head.spdnet.bimap_layers:
        frame = bimap.weight.detach() if frame is None else frame @ bimap.weight.detach()
    return frame


def diagnose(cfg, count: int) -> dict:
    model, split = build_network(cfg)
    dm = build_datamodule(cfg, cfg.data.objects[0], model, split)
    dm.setup("fit")
    batch = torch.utils.data.default_collate([dm._cached["train"][i] for i in range(count)])
    head = model.head
    with torch.no_grad():
        features = split.suffix(batch["features"])
        cov = head.pool(features)
        out = head.decode(head.reduce(cov))
    eig, vec = torch.linalg.eigh(cov)  # ascending
    trace = eig.sum(-1)
    frame = head_frame(head).to(cov.dtype)
    top = vec[..., -1]  # (B, N) top eigenvector of each Sigma
    captured = (top @ frame).pow(2).sum(-1)  # share of the top eigenvector inside span(W)
    t_gt = batch["t"].float()
    t_norm = (t_gt - torch.as_tensor(dm.normalizer.t_min)) / torch.as_tensor(dm.normalizer.t_range)
    rot = torch.rad2deg(geodesic_distance(out["R"], batch["R"].float()))
    parts = head.compute_loss(out, batch["R"].float(), t_norm.float())
    steps = stiefel_and_adam_steps(model, split, head, batch, t_norm, cfg.optim)
    spd_diag = torch.diagonal(out["spd"], dim1=-2, dim2=-1)
    return {
        "seed": cfg.seed,
        "sigma_mean_eig": round(float((trace / cov.shape[-1]).mean()), 4),
        "sigma_top_share": round(float((eig[..., -1] / trace).mean()), 4),
        "frame_captures_top_eigvec": round(float(captured.mean()), 4),
        "S_diag_log10_mean": [round(float(x), 2) for x in spd_diag.log10().mean(0)],
        "t_init_mean": [round(float(x), 2) for x in out["t"].mean(0)],
        "t_init_std": [round(float(x), 3) for x in out["t"].std(0)],
        "t_target_mean": [round(float(x), 2) for x in t_norm.mean(0)],
        "t_target_std": [round(float(x), 3) for x in t_norm.std(0)],
        "rot_init_deg_mean": round(float(rot.mean()), 1),
        "loss": {k: round(float(v), 3) for k, v in parts.items()},
        **steps,
    }


def stiefel_and_adam_steps(model, split, head, batch, t_norm, optim) -> dict:
    """The first step's size: each BiMap's Riemannian step stiefel_lr |grad_T| relative to |W| (Frobenius),
    against Adam's first step of the trainable backbone (lr per entry: lr / rms(weight) relative)."""
    model.zero_grad()
    out = head(split.suffix(batch["features"]))
    head.compute_loss(out, batch["R"].float(), t_norm.float())["loss"].backward()
    stiefel = []
    for bimap in head.spdnet.bimap_layers:
        w, g = bimap.weight.detach(), bimap.weight.grad
        tangent = bimap.weight.manifold.proju(w, g)
        stiefel.append(float(optim.stiefel_lr * tangent.norm() / w.norm()))
    adam = torch.tensor(
        [
            float(optim.lr / p.detach().pow(2).mean().sqrt())
            for module in split.suffix_modules
            for p in module.parameters()
            if p.requires_grad and p.ndim > 1  # conv kernels (Adam's first step is lr per entry)
        ]
    )
    return {
        "stiefel_step_rel": [f"{x:.2e}" for x in stiefel],
        "adam_step_rel_backbone_median": f"{float(adam.median()):.2e}",
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", required=True)
    parser.add_argument("--cache", required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--count", type=int, default=256)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    for seed in args.seeds:
        cfg = load_config(
            "demo",
            [
                "synth.n_train=2000",
                f"data.root={args.data}",
                f"data.cache_dir={args.cache}",
                "trainer.progress_bar=false",
                f"seed={seed}",
                *args.overrides,
            ],
        )
        print(json.dumps(diagnose(cfg, args.count)), flush=True)


if __name__ == "__main__":
    main()
