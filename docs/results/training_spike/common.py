"""Shared set-up of the training-spike scripts: the benchmark's duck with its feature cache."""

from __future__ import annotations

import argparse

from cov2pose.engine.config import Config, load_config


def parse(description: str, positionals: dict[str, str], **options) -> argparse.Namespace:
    """Positionals (name -> help), --data, --cache, other options (name -> add_argument keywords), then the
    config overrides."""
    p = argparse.ArgumentParser(description=description)
    for name, text in positionals.items():
        p.add_argument(name, help=text)
    p.add_argument("--data", required=True, help="the rendered benchmark (cov2pose benchmark's DIR/data)")
    p.add_argument("--cache", required=True, help="its feature cache (DIR/run/feature_cache)")
    for name, keywords in options.items():
        p.add_argument(f"--{name.replace('_', '-')}", **keywords)
    p.add_argument("overrides", nargs="*", help="KEY=VALUE overrides of configs/benchmark.yaml")
    return p.parse_args()


def duck_config(args: argparse.Namespace, *extra: str) -> Config:
    return load_config(
        "benchmark",
        [
            f"data.root={args.data}",
            "data.objects=[1]",
            f"data.cache_dir={args.cache}",
            *extra,
            *args.overrides,
        ],
    )
