"""Training throughput (images / s) of the paper config and the demo config, on this machine.

    python benchmarks/bench_train_throughput.py [--steps 3] [--paper-batch 2] [--skip-paper]

One training step = forward + loss + backward + MixedOptimizer step through the engine's PoseLitModule, on
random images and poses (the speed does not depend on the data). Each row is also given as a ratio to the
backbone's inference-only forward pass at the same size, measured in the same run, so that figures from a
busy shared CPU stay comparable. The demo config is measured as the demo trains it (cached prefix features
of the frozen early stages, the last backbone stages and the SPD head trained) and, for comparison, with the
whole backbone training on images.
"""

from __future__ import annotations

import argparse
import time

import torch


def _timed(fn, steps: int) -> float:
    fn()  # warm-up (allocations, lazy init)
    tic = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - tic) / steps


def _module(cfg, split=None):
    from cov2pose.engine.config import apply_overrides
    from cov2pose.engine.training.lightning_module import PoseLitModule
    from cov2pose.models import build_model
    from cov2pose.pose import TranslationNormalizer

    model = build_model(cfg.model.network().without_downloads())
    if cfg.model.trainable_stages is not None:
        from cov2pose.engine.training.backbone_split import BackboneSplit

        split = BackboneSplit(model.backbone, cfg.model.trainable_stages)
        split.freeze_prefix()
    # the cosine schedule needs a Trainer's step count; the schedule does not change a step's cost
    cfg = apply_overrides(cfg, ["optim.schedule=plateau"])
    normalizer = TranslationNormalizer(t_min=[-100.0, -100.0, 300.0], t_range=[200.0, 200.0, 400.0])
    module = PoseLitModule(model, cfg.optim, normalizer, split=split, loss_weight=cfg.loss.weight)
    optimizer = module.configure_optimizers()["optimizer"]
    return module, model, split, optimizer


def measure(name: str, cfg, batch: int, steps: int, cached: bool) -> dict:
    module, model, split, optimizer = _module(cfg)
    h, w = cfg.model.input_size
    images = torch.randn(batch, 3, h, w)
    poses = {"R": torch.eye(3).expand(batch, 3, 3).clone(), "t": torch.tensor([[0.0, 0.0, 500.0]] * batch)}
    model.train()
    if split is not None:
        split.freeze_prefix()
    if cached:
        with torch.no_grad():
            features = split.prefix(images) if split is not None else model.backbone(images)
        batch_data = {"features": features, **poses}
    else:
        batch_data = {"image": images, **poses}
    module.log = lambda *a, **k: None  # no trainer attached: logging is a no-op here

    def train_step():
        optimizer.zero_grad(set_to_none=True)
        loss = module.training_step(batch_data, 0)
        loss.backward()
        optimizer.step()

    def forward_only():
        with torch.no_grad():
            model.backbone.eval()
            model.backbone(images)

    t_train = _timed(train_step, steps)
    t_forward = _timed(forward_only, steps)
    return {"name": name, "batch": batch, "train_ips": batch / t_train, "forward_ips": batch / t_forward}


def main() -> None:
    from cov2pose.engine.config import load_config

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--paper-batch", type=int, default=2, help="batch of the paper config (paper: 8)")
    parser.add_argument("--skip-paper", action="store_true", help="demo config only (B6 is slow on a CPU)")
    args = parser.parse_args()
    torch.manual_seed(0)

    demo = load_config("demo")
    rows = [
        measure(
            "demo: cached prefix, last stages + SPD head",
            demo,
            demo.trainer.batch_size,
            args.steps,
            cached=True,
        ),
        measure(
            "demo network, whole backbone training",
            load_config("demo", ["model.trainable_stages=null", "data.cache_features=false"]),
            8,
            args.steps,
            cached=False,
        ),
    ]
    if not args.skip_paper:
        rows.append(
            measure(
                "paper: tf_efficientnet_b6 528x528, end to end",
                load_config("lm"),
                args.paper_batch,
                max(1, args.steps - 1),
                cached=False,
            )
        )
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'config':48s} {'batch':>5s} {'train img/s':>12s} {'fwd img/s':>10s} {'train/fwd':>9s}")
    for r in rows:
        print(
            f"{r['name']:48s} {r['batch']:5d} {r['train_ips']:12.2f} {r['forward_ips']:10.2f} "
            f"{r['train_ips'] / r['forward_ips']:9.3f}"
        )


if __name__ == "__main__":
    main()
