"""``cov2pose demo [--out DIR] [--quick]``: synthesise data, train, evaluate; the whole pipeline on a CPU."""

from __future__ import annotations

import argparse


def add_arguments(
    parser: argparse.ArgumentParser, default_out: str = "cov2pose-demo", config: str = "demo"
) -> None:
    parser.add_argument("--out", default=default_out, help=f"output directory (default: ./{default_out})")
    parser.add_argument(
        "--quick", action="store_true", help=f"a smaller, faster run (the overrides in configs/{config}.yaml)"
    )
    parser.add_argument(
        "overrides",
        nargs="*",
        metavar="KEY=VALUE",
        help=f"overrides of configs/{config}.yaml, e.g. trainer.max_epochs=10 synth.n_train=500",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from cov2pose.engine.studies.demo import DEMO

    return run_pipeline(args, DEMO)


def run_pipeline(args: argparse.Namespace, pipeline) -> int:
    from cov2pose.engine.studies.demo import run_demo

    metrics = run_demo(
        args.out, quick=args.quick, overrides=args.overrides, progress=not args.no_progress, pipeline=pipeline
    )
    print_summary(metrics, args.out, pipeline.command)
    return 0


def print_summary(metrics: dict, out_dir: str, command: str) -> None:
    """What a finished ``demo`` / ``benchmark`` / ``two-stage`` run scored and wrote where."""
    from pathlib import Path

    from cov2pose.engine.inference.evaluation import summarize

    out = Path(out_dir)
    timing = ", ".join(f"{k} {v:.0f} s" for k, v in metrics["timing_s"].items())
    print()
    print(f"{command} finished ({timing})")
    if "first_stage" in metrics:
        print(f"  first stage (whole image), ADD(-S): {summarize(metrics['first_stage'])}")
        print("  second stage (crops around the first stage's estimates), the results below:")
    print(f"  ADD(-S) on the test split: {summarize(metrics)}")
    if "ar_mssd" in metrics["mean"]:
        from cov2pose.engine.inference.bop_ar import AR_KEYS

        print(f"  BOP AR (%): {summarize(metrics, AR_KEYS)}")
    print(f"  report:       {out / 'report.md'}")
    print(f"  metrics:      {out / 'metrics.json'}   results (BOP19): {out / 'results.csv'}")
    print(f"  pictures:     {out / 'vis'}/  (prediction blue, ground truth green; training curves)")
    print(f"  checkpoints:  {out / 'run'}/obj_*/best.safetensors   logs: tensorboard --logdir {out / 'run'}")
