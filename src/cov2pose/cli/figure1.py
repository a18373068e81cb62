"""``cov2pose figure1 [--out DIR] [--images 200]``: the paper's Figure 1 study, fixed / random backgrounds."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", default="cov2pose-figure1", help="output directory (default: ./cov2pose-figure1)"
    )
    parser.add_argument(
        "--config", default="benchmark", help="views and backbone of this config (default: benchmark)"
    )
    parser.add_argument("--images", type=int, default=200, help="images per setting (default: 200)")
    parser.add_argument("--bins", type=int, default=10, help="pose-distance bins (default: 10)")
    parser.add_argument(
        "--bootstrap", type=int, default=200, help="bootstrap resamples (default: 200; 0: none)"
    )
    parser.add_argument("--data", default=None, help="a BOP dataset of yours instead of rendered views")
    parser.add_argument("--split", default="train", help="with --data: the split folder (default: train)")
    parser.add_argument("--obj-id", type=int, default=1, help="with --data: the object (default: 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument(
        "overrides",
        nargs="*",
        metavar="KEY=VALUE",
        help="overrides of the config (model.*, synth.*); model.input_size=[544,544]: Lite0's 17 x 17 "
        "feature map, the paper's N = 289",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cov2pose.engine.config import load_config
    from cov2pose.engine.studies.figure1 import run_figure1

    if args.images < 3:
        raise ValueError(f"--images {args.images}: expected at least 3")
    cfg = load_config(args.config, args.overrides)
    data = None if args.data is None else (Path(args.data), args.split, args.obj_id)
    run_figure1(cfg, args.out, args.images, args.bins, args.bootstrap, not args.no_progress, data)
    out = Path(args.out)
    print((out / "figure1.md").read_text())
    print(f"cov2pose figure1: wrote {out / 'figure1.json'}, {out / 'figure1.md'} and {out}/figure1_*.png")
    return 0
