"""``cov2pose export CHECKPOINT --out model.pt2 [--overwrite]``."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="a .safetensors model or a run directory")
    parser.add_argument("--out", required=True, help="the .pt2 file to write (a torch.export program)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")


def run(args: argparse.Namespace) -> int:
    from cov2pose.engine.inference.export import export_checkpoint

    card = export_checkpoint(args.checkpoint, args.out, overwrite=args.overwrite)
    height, width = card["image_size"]
    print(
        f"wrote {args.out}: uint8 RGB (B, {height}, {width}, 3) -> R (B, 3, 3), t (B, 3), valid (B,); "
        "load it with torch.export.load(path).module()"
    )
    return 0
