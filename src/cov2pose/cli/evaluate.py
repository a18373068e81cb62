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
    parser.add_argument(
        "--metrics",
        default="add,ar",
        help="comma-separated: add (ADD(-S), AUC; always scored), ar (the BOP Challenge's AR: VSD, MSSD, "
        "MSPD; BOP datasets; VSD needs depth/). Default: add,ar",
    )


def run(args: argparse.Namespace) -> int:
    from cov2pose.engine.inference.bop_ar import AR_KEYS
    from cov2pose.engine.inference.evaluation import ADD_S_KEY, evaluate, summarize

    options = {name: getattr(args, name) for name in ("split", "batch_size", "num_vis", "device", "metrics")}
    metrics = evaluate(args.checkpoint, args.data, args.out, progress=not args.no_progress, **options)
    print(summarize(metrics, (ADD_S_KEY, *AR_KEYS)))
    if metrics.get("vsd_unavailable"):
        print(f"VSD and AR unavailable: {metrics['vsd_unavailable']}")
    print(f"wrote {args.out}/results.csv, metrics.json, report.md and vis/")
    return 0
