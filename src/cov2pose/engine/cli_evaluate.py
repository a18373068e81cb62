"""``cov2pose evaluate CHECKPOINT --data DIR [--split test] --out DIR``."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint", help="a .safetensors model, a run directory (obj_*/), or a training out_dir"
    )
    parser.add_argument("--data", required=True, help="dataset root (BOP: the folder with models/ and test/)")
    parser.add_argument("--split", default="test", help="split folder to evaluate on (default: test)")
    parser.add_argument(
        "--out", required=True, help="output directory (results.csv, metrics.json, report.md, vis/)"
    )
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--num-vis", type=int, default=6, help="pictures with 3D boxes per object")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from cov2pose.engine.evaluation import evaluate, summarize

    options = {name: getattr(args, name) for name in ("split", "batch_size", "num_vis", "device")}
    metrics = evaluate(args.checkpoint, args.data, args.out, progress=not args.no_progress, **options)
    print(summarize(metrics))
    print(f"wrote {args.out}/results.csv, metrics.json, report.md and vis/")
    return 0
