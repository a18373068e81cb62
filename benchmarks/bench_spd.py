"""SPDNet (cov2pose.spd) against a plain-autograd BiMap / eigh / clamp stack with the same weights.

    python benchmarks/bench_spd.py [--threads 2] [--reps 15]

Inputs: spatial covariances of random (B, C, 17, 17) features, full rank (C = 2304, as EfficientNet-B6 gives)
and rank-deficient (C = 64 < 289), plus the identity (all eigenvalues equal). Prints the median time of the
forward pass (no grad) and of forward + backward (gradients for the input and all weights), the ratio
ours / plain, whether each gradient is finite, and the input gradient's relative error against a float64 run
of cov2pose.spd (whose gradients the tests hold to finite differences).
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable

import torch
from timing import CLOCKS
from torch import Tensor, nn

from cov2pose.spd import SPDNet, spatial_covariance


class PlainSPDStack(nn.Module):
    """BiMap -> eigh -> clamp -> reconstruct, differentiated by plain autograd."""

    def __init__(self, weights: list[Tensor], eps: float) -> None:
        super().__init__()
        self.weights = nn.ParameterList(nn.Parameter(w.detach().clone()) for w in weights)
        self.eps = eps

    def forward(self, x: Tensor) -> Tensor:
        for w in self.weights:
            x = w.mT @ (x @ w)  # the faster order of the two, as BiMap uses
            eigenvalues, eigenvectors = torch.linalg.eigh(x)
            x = (eigenvectors * eigenvalues.clamp_min(self.eps).unsqueeze(-2)) @ eigenvectors.mT
        return x


def forward_only(net: nn.Module, x: Tensor) -> None:
    with torch.no_grad():
        net(x)


def forward_backward(net: nn.Module, x: Tensor, upstream: Tensor) -> list[Tensor]:
    """Returns [input gradient, weight gradients...]."""
    x = x.detach().clone().requires_grad_(True)
    net.zero_grad(set_to_none=True)
    (net(x) * upstream).sum().backward()
    return [x.grad] + [p.grad for p in net.parameters()]


def median_ms(fns: dict[str, Callable[[], object]], reps: int, warmup: int, clock: str) -> dict[str, float]:
    """Median time per function, the functions interleaved so that machine load hits all alike."""
    now = CLOCKS[clock]
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times = {name: [] for name in fns}
    for _ in range(reps):
        for name, fn in fns.items():
            start = now()
            fn()
            times[name].append(1e3 * (now() - start))
    return {name: statistics.median(t) for name, t in times.items()}


def time_passes(
    ours: nn.Module, plain: nn.Module, x: Tensor, upstream: Tensor, args: argparse.Namespace
) -> dict[str, dict[str, float]]:
    """{"forward": {"ours": ms, "plain": ms}, "fwd+bwd": {...}}."""
    forward = {"ours": lambda: forward_only(ours, x), "plain": lambda: forward_only(plain, x)}
    both = {
        "ours": lambda: forward_backward(ours, x, upstream),
        "plain": lambda: forward_backward(plain, x, upstream),
    }
    return {
        "forward": median_ms(forward, args.reps, args.warmup, args.clock),
        "fwd+bwd": median_ms(both, args.reps, args.warmup, args.clock),
    }


def relative_error(value: Tensor, reference: Tensor) -> float:
    return float((value.double() - reference).norm() / reference.norm().clamp_min(1e-300))


def finite_status(grads: list[Tensor]) -> str:
    bad = sum(not bool(torch.isfinite(g).all()) for g in grads)
    return "finite" if bad == 0 else f"NaN/Inf in {bad}/{len(grads)}"


def make_inputs(args: argparse.Namespace, generator: torch.Generator) -> dict[str, Tensor]:
    n = args.size * args.size
    full = torch.randn(args.batch, args.channels, args.size, args.size, generator=generator)
    deficient = torch.randn(args.batch, args.rank_channels, args.size, args.size, generator=generator)
    return {
        f"full rank (C={args.channels})": spatial_covariance(full),
        f"rank-deficient (C={args.rank_channels})": spatial_covariance(deficient),
        "identity (repeated eigenvalues)": torch.eye(n).expand(args.batch, n, n).contiguous(),
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--channels", type=int, default=2304, help="channels of the full-rank features")
    parser.add_argument(
        "--rank-channels", type=int, default=64, help="channels of the rank-deficient features"
    )
    parser.add_argument("--size", type=int, default=17, help="feature map height = width (N = size^2)")
    parser.add_argument("--dims", default="128,64,16,4", help="BiMap output sizes after N")
    parser.add_argument("--eps", type=float, default=1e-4)
    parser.add_argument("--reps", type=int, default=15)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--clock",
        choices=sorted(CLOCKS),
        default="wall",
        help="wall: elapsed time; cpu: process CPU time (steadier on a shared machine, sums all threads)",
    )
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    generator = torch.Generator().manual_seed(args.seed)

    dims = [args.size * args.size] + [int(d) for d in args.dims.split(",")]
    ours = SPDNet(dims, eps=args.eps)
    plain = PlainSPDStack([layer.weight for layer in ours.bimap_layers], args.eps)
    reference = SPDNet(dims, eps=args.eps).double()
    reference.load_state_dict({k: v.double() for k, v in ours.state_dict().items()})
    upstream = torch.randn(dims[-1], dims[-1], generator=generator)
    upstream = upstream + upstream.mT

    print(
        f"SPDNet {' -> '.join(map(str, dims))}, batch {args.batch}, float32, eps {args.eps:g}, "
        f"{torch.get_num_threads()} thread(s), {args.clock} clock, "
        f"median of {args.reps} (after {args.warmup} warm-up)"
    )
    header = f"{'input':34s} {'pass':8s} {'ours ms':>9s} {'plain ms':>9s} {'ratio':>6s}"
    print(header)
    print("-" * len(header))
    notes = []
    for name, x in make_inputs(args, generator).items():
        for label, timings in time_passes(ours, plain, x, upstream, args).items():
            ratio = timings["ours"] / timings["plain"]
            first = name if label == "forward" else ""
            print(f"{first:34s} {label:8s} {timings['ours']:9.2f} {timings['plain']:9.2f} {ratio:6.2f}")
        grads_ours = forward_backward(ours, x, upstream)
        lifted = ", ".join(f"{layer.last_lifted_fraction:.3f}" for layer in ours.reeig_layers)
        grads_plain = forward_backward(plain, x, upstream)
        grad_reference = forward_backward(reference, x.double(), upstream.double())[0]
        notes.append(
            f"{name}: lifted fractions per ReEig [{lifted}]; gradients ours {finite_status(grads_ours)}, "
            f"plain {finite_status(grads_plain)}; input-gradient rel. error vs float64: "
            f"ours {relative_error(grads_ours[0], grad_reference):.1e}, "
            f"plain {relative_error(grads_plain[0], grad_reference):.1e}"
        )
    print()
    for note in notes:
        print(note)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
