"""``cov2pose train CONFIG [key=value ...]``: train one model per object of the config."""

from __future__ import annotations

import argparse
import sys


def add_config_arguments(parser: argparse.ArgumentParser, overrides_help: str) -> None:
    """CONFIG and its KEY=VALUE overrides (``train``, ``two-stage``)."""
    parser.add_argument(
        "config", help="YAML config file, or the name of a shipped one (lm, lmo, ycbv, demo, benchmark, ...)"
    )
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help=overrides_help)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(
        parser, "dotted overrides, e.g. data.root=/data/lmo model.head=mlp trainer.max_epochs=3"
    )
    parser.add_argument(
        "--resume",
        metavar="CKPT|auto",
        default=None,
        help="continue from a Lightning checkpoint, or 'auto': each object's checkpoints/last.ckpt",
    )


def run(args: argparse.Namespace) -> int:
    from cov2pose.engine.config import load_config
    from cov2pose.engine.training.run import train

    overrides = list(args.overrides)
    if args.resume is not None:
        overrides.append(f"trainer.resume={args.resume}")
    results = train(load_config(args.config, overrides))
    code = 0
    for result in results:
        if result.status == "finished":
            print(f"object {result.obj_id}: best checkpoint {result.best}  (run: {result.run_dir})")
        else:
            print(f"cov2pose train: {result.message}", file=sys.stderr)
            code = 130 if result.status == "interrupted" else 1
    return code
