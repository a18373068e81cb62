"""Backbone forward time with and without channels_last memory format (why ``channels_last: true`` is the
default for CNN backbones). Both variants run alternately in the same process; best of N repetitions.
``--clock cpu`` measures process CPU time (steadier on a busy shared machine; it sums the threads).

Run: OMP_NUM_THREADS=2 python benchmarks/bench_model_channels_last.py [--quick] [--clock cpu]
"""

from __future__ import annotations

import argparse
import time

import timing
import torch

from cov2pose.models import create_backbone

CASES = [
    ("efficientnet_lite0", 256, 8),
    ("tf_efficientnet_b6", 528, 1),
    ("resnet50", 224, 8),
]


CLOCK = time.perf_counter  # set from --clock in main()


def best_of(fn, repeats: int) -> float:
    return timing.best_time(fn, repeats, CLOCK)


@torch.no_grad()
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    timing.add_clock_arguments(parser)
    args = parser.parse_args()
    global CLOCK
    CLOCK = timing.clock_from(args)
    print(f"clock: {args.clock}, {args.threads} threads")
    repeats = 2 if args.quick else 3
    print(
        f"{'backbone':<20} {'input':>7} {'batch':>5} {'NCHW ms':>9} {'channels_last ms':>17} {'speed-up':>9}"
    )
    for name, size, batch in CASES:
        torch.manual_seed(0)
        nchw = create_backbone(name, channels_last=False).eval()
        cl = create_backbone(name, channels_last=True).eval()
        cl.load_state_dict(nchw.state_dict())
        x = torch.randn(batch, 3, size, size)
        nchw(x), cl(x)  # warm-up
        t_nchw, t_cl = float("inf"), float("inf")
        for _ in range(repeats):  # alternate, so that load changes hit both
            t_nchw = min(t_nchw, best_of(lambda: nchw(x), 1))  # noqa: B023
            t_cl = min(t_cl, best_of(lambda: cl(x), 1))  # noqa: B023
        print(f"{name:<20} {size:>7} {batch:>5} {1e3 * t_nchw:9.1f} {1e3 * t_cl:17.1f} {t_nchw / t_cl:8.2f}x")


if __name__ == "__main__":
    main()
