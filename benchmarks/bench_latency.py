"""Cov2Pose inference latency split into backbone / covariance pooling / SPD head / decode (issue 5, sec. 6).

1. The paper config (tf_efficientnet_b6, 528 x 528 -> 17 x 17 x 2304, N = 289) and the demo config
   (efficientnet_lite0, 256 x 256 -> 8 x 8 x 1280, N = 64) at batch 1 and 8, with the SPD head in float32 and
   float64, and the same network with the first-order baseline head (global average pool + MLP): the ratio
   column is the network's total time over the baseline network's total time, measured in the same run.
2. Supplementary E's table: covariance pooling and SPD head time at H x W = 8^2, 17^2, 25^2 (C = 2304), next
   to the paper's A100 numbers; "head" runs the code as it is (ReEig's Cholesky shortcut skips the
   eigendecomposition when no eigenvalue needs lifting), "head, always eigh" forces one eigendecomposition per
   ReEig layer as a plain implementation would.

Random initialisation (timing only). Times are the best of N repetitions (the least disturbed on a shared
machine); ``--clock cpu`` uses process CPU time instead of wall time (it sums the threads).

Run: OMP_NUM_THREADS=2 python benchmarks/bench_latency.py [--quick] [--clock cpu] [--part split|resolution]
"""

from __future__ import annotations

import argparse
import time

import timing
import torch

from cov2pose.models import build_head, create_backbone
from cov2pose.spd import reeig

PAPER_A100 = {8: (0.38, 7.8), 17: (0.50, 23.8), 25: (0.61, 68.6)}  # H: (CovPool ms, SPD head ms), suppl. E


CLOCK = time.perf_counter  # set from --clock in main()


def best_time(fn, repeats: int, warmup: int = 1) -> float:
    """Best of ``repeats`` timings after ``warmup`` calls."""
    return timing.best_time(fn, repeats, CLOCK, warmup)


def spdnet_always_eigh(head, x: torch.Tensor) -> torch.Tensor:
    """The head's SPDNet with an eigendecomposition in every ReEig (no Cholesky shortcut)."""
    for bimap, layer in zip(head.spdnet.bimap_layers, head.spdnet.reeig_layers, strict=True):
        x = reeig(bimap(x), layer.eps, use_shortcut=False)
    return x


def head_split(head, features: torch.Tensor, repeats: int) -> dict[str, float]:
    """Best seconds of head.pool, head.reduce, head.decode on ``features``."""
    pooled = head.pool(features)
    reduced = head.reduce(pooled)
    return {
        "pool": best_time(lambda: head.pool(features), repeats),
        "head": best_time(lambda: head.reduce(pooled), repeats),
        "decode": best_time(lambda: head.decode(reduced), repeats),
    }


@torch.no_grad()
def latency_table(quick: bool) -> None:
    configs = [
        ("demo", "efficientnet_lite0", 256),
        ("paper", "tf_efficientnet_b6", 528),
    ]
    print("1. Latency split (ms), random init, no_grad, channels_last backbone, 2 threads")
    header = ("config", "batch", "head", "backbone", "covpool", "SPD head", "decode", "total", "vs gap_mlp")
    print("  {:<6} {:>5} {:<18} {:>9} {:>8} {:>9} {:>7} {:>9} {:>10}".format(*header))
    for label, name, size in configs:
        torch.manual_seed(0)
        backbone = create_backbone(name).eval()
        for batch in (1, 8):
            heavy = label == "paper" and batch == 8
            repeats = 1 if (heavy and quick) else (2 if heavy else (3 if quick else 4))
            x = torch.randn(batch, 3, size, size)
            features = backbone(x)  # also the warm-up
            t_backbone = best_time(lambda: backbone(x), repeats, warmup=0)  # noqa: B023
            shape = tuple(features.shape[1:])
            rows = {}
            for head_name, dtype in (
                ("gap_mlp", torch.float32),
                ("spd", torch.float32),
                ("spd", torch.float64),
            ):
                head = build_head(head_name, shape, dtype=dtype).eval()
                parts = head_split(head, features, repeats=3 if quick else 10)
                rows[(head_name, dtype)] = parts
            base = t_backbone + sum(rows[("gap_mlp", torch.float32)].values())
            for (head_name, dtype), parts in rows.items():
                total = t_backbone + sum(parts.values())
                tag = head_name if head_name == "gap_mlp" else f"spd {str(dtype)[6:]}"
                if head_name == "spd" and dtype == torch.float32:
                    tag += f" N={shape[1] * shape[2]}"
                print(
                    f"  {label:<6} {batch:>5} {tag:<18} {1e3 * t_backbone:9.1f} {1e3 * parts['pool']:8.2f} "
                    f"{1e3 * parts['head']:9.2f} {1e3 * parts['decode']:7.2f} {1e3 * total:9.1f} "
                    f"{total / base:9.3f}x"
                )
    print("  (gap_mlp: 'covpool' = global average pool, 'SPD head' = its MLP; float64 = head_dtype float64)")


@torch.no_grad()
def supplementary_table(quick: bool) -> None:
    print("\n2. Supplementary E: CovPool and SPD head time (ms) on (B, 2304, H, W) features, auto SPD sizes")
    header = ("H x W", "batch", "dims", "covpool", "head", "head,always eigh", "head vs 17^2", "paper A100")
    print("  {:<6} {:>5} {:<22} {:>8} {:>8} {:>16} {:>12}  {}".format(*header))
    repeats = 3 if quick else 10
    for batch in (1, 8):
        results = {}
        for h in (8, 17, 25):
            torch.manual_seed(0)
            features = torch.rand(batch, 2304, h, h)
            head = build_head("spd", (2304, h, h)).eval()
            parts = head_split(head, features, repeats)
            pooled = head.pool(features)
            always = best_time(lambda: spdnet_always_eigh(head, pooled), repeats)  # noqa: B023
            results[h] = (head.dims, parts["pool"], parts["head"] + parts["decode"], always + parts["decode"])
        for h, (dims, pool, head_t, always) in results.items():
            paper = PAPER_A100[h]
            print(
                f"  {f'{h}^2':<6} {batch:>5} {str(dims):<22} {1e3 * pool:8.2f} {1e3 * head_t:8.2f} "
                f"{1e3 * always:16.2f} {head_t / results[17][2]:11.2f}x  {paper[0]:.2f} / {paper[1]:.1f}"
            )
    print("  ('head' includes the decode; paper: CovPool / SPD head per image on an A100 GPU)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--part", choices=("all", "split", "resolution"), default="all", help="1, 2 or both")
    timing.add_clock_arguments(parser)
    args = parser.parse_args()
    global CLOCK
    CLOCK = timing.clock_from(args)
    print(f"clock: {args.clock}, {args.threads} threads, best of N repetitions")
    t0 = time.perf_counter()
    if args.part in ("all", "split"):
        latency_table(args.quick)
    if args.part in ("all", "resolution"):
        supplementary_table(args.quick)
    print(f"\n(total benchmark time {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
