"""``cov2pose two-stage CONFIG [key=value ...] --out DIR [--resume]``: a whole-image model and a crop model
per object on any BOP dataset (see :func:`cov2pose.engine.studies.second_stage.run_two_stage`)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from cov2pose.cli.train import add_config_arguments

    add_config_arguments(
        parser,
        "dotted overrides of both stages, e.g. data.root=/data/lmo data.objects=[1,5] "
        "demo.second_stage.overrides=[trainer.max_epochs=4] (the crop model's own)",
    )
    parser.add_argument(
        "--out",
        required=True,
        help="output directory (a new or empty folder; an earlier run's with --resume)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out: each model trains on from its last whole epoch (a finished one is "
        "kept), the crops are kept where the first stage's boxes are unchanged",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from cov2pose.cli.demo import print_summary
    from cov2pose.engine.studies.second_stage import COMMAND, run_two_stage

    metrics = run_two_stage(
        args.config, args.out, args.overrides, progress=not args.no_progress, resume=args.resume
    )
    print_summary(metrics, args.out, f"cov2pose {COMMAND}")
    return 0
