"""What the benchmark scripts share: the ``--threads`` / ``--clock`` options and a best-of-N timer.

Imported as ``from timing import ...``: the scripts run as ``python benchmarks/bench_*.py``, which puts this
folder on the path.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

# cpu: process CPU time, steadier on a busy shared machine (it sums the threads)
CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}


def add_clock_arguments(parser: argparse.ArgumentParser, threads: int = 2) -> None:
    parser.add_argument("--threads", type=int, default=threads, help=f"torch threads (default {threads})")
    parser.add_argument("--clock", choices=sorted(CLOCKS), default="wall", help="wall or process CPU time")


def clock_from(args: argparse.Namespace) -> Callable[[], float]:
    """Apply ``--threads`` and return the ``--clock``."""
    torch.set_num_threads(args.threads)
    return CLOCKS[args.clock]


def best_time(fn: Callable[[], object], repeats: int, clock: Callable[[], float], warmup: int = 0) -> float:
    """The least disturbed of ``repeats`` timings of ``fn`` (seconds), after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best
