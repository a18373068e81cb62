"""``cov2pose ablate [--study paper|symmetry] [--config benchmark] [--seeds 0 1 2] [--out DIR]``."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--study",
        default="paper",
        choices=("paper", "symmetry", "recipe"),
        help="paper: Tables 4/5 ablations and two controls; symmetry: the symmetry pilot's three losses; "
        "recipe: CPU recipes (trainable stages, schedule) against the first-order head",
    )
    parser.add_argument(
        "--config", default="benchmark", help="base config with a synth section (default: benchmark; or demo)"
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds (default: 0 1 2)")
    parser.add_argument("--variants", nargs="+", default=None, help="a subset of the study's variants")
    parser.add_argument(
        "--out", default="cov2pose-ablate", help="output directory (default: ./cov2pose-ablate)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="overrides of the base config")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cov2pose.engine.config import load_config
    from cov2pose.engine.studies.ablation import run_study

    base = load_config(
        args.config, [*args.overrides, f"trainer.progress_bar={str(not args.no_progress).lower()}"]
    )
    run_study(
        base, args.study, args.out, seeds=args.seeds, variants=args.variants, progress=not args.no_progress
    )
    out = Path(args.out)
    print(
        f"\ncov2pose ablate finished: {out / 'study.md'} (table), {out / 'study.json'}, {out / 'study.png'}"
    )
    print((out / "study.md").read_text())
    return 0
