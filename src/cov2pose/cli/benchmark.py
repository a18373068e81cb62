"""``cov2pose benchmark [--out DIR] [--quick]``: the LM-O-like CPU benchmark, rendered, trained, evaluated.

Four objects (textured, symmetric, textureless, a printed box), LINEMOD-like views, occlusion
(configs/benchmark.yaml); a report with per-object and mean ADD(-S), rotation and translation errors and the
wall time of each stage.
"""

from __future__ import annotations

import argparse

from cov2pose.cli import demo as cli_demo


def add_arguments(parser: argparse.ArgumentParser) -> None:
    cli_demo.add_arguments(parser, default_out="cov2pose-benchmark", config="benchmark")


def run(args: argparse.Namespace) -> int:
    from cov2pose.engine.studies.demo import BENCHMARK

    return cli_demo.run_pipeline(args, BENCHMARK)
