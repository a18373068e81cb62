"""``cov2pose predict CHECKPOINT IMAGE_OR_DIR... --out results.csv [--vis DIR]``."""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="a .safetensors model or a run directory")
    parser.add_argument("inputs", nargs="+", metavar="IMAGE_OR_DIR", help="images, or directories of images")
    parser.add_argument("--out", required=True, help="BOP19 results CSV to write")
    parser.add_argument(
        "--vis", default=None, metavar="DIR", help="also draw the predicted 3D boxes (blue) here"
    )
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")


def run(args: argparse.Namespace) -> int:
    from cov2pose.engine.inference.prediction import predict

    options = {"vis_dir": args.vis, "batch_size": args.batch_size, "device": args.device}
    rows = predict(args.checkpoint, args.inputs, args.out, overwrite=args.overwrite, **options)
    print(f"wrote {len(rows)} poses to {args.out}" + (f" and pictures to {args.vis}" if args.vis else ""))
    degenerate = sum(not row["valid"] for row in rows)
    if degenerate:
        print(
            f"cov2pose predict: {degenerate} of {len(rows)} poses have a degenerate rotation (the network's "
            "6D output had no direction): a fallback rotation with score 0",
            file=sys.stderr,
        )
    return 0
