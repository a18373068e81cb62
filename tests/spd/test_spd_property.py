"""A property-based sweep: random and adversarial SPD inputs through SPDNet forward and backward."""

from __future__ import annotations

import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from spd_testing import random_orthogonal, random_symmetric

from cov2pose.spd import SPDNet

N = 8


def adversarial_input(kind: str, seed: int, scale_exponent: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    if kind == "identity":
        x = torch.eye(N, dtype=torch.float64)
    elif kind == "zero":
        x = torch.zeros(N, N, dtype=torch.float64)
    elif kind.startswith("rank"):  # fewer samples than dimensions
        samples = int(kind[4:])
        a = torch.randn(samples, N, generator=generator, dtype=torch.float64)
        a = a - a.mean(0) if samples > 1 else a
        x = a.T @ a
    elif kind == "huge condition":
        exponents = torch.linspace(-12, 6, N, dtype=torch.float64)
        q = random_orthogonal(N, seed)
        x = (q * 10.0**exponents) @ q.T
    elif kind == "repeated":
        values = torch.tensor([1e-6] * 3 + [1.0] * 3 + [50.0] * 2, dtype=torch.float64)
        q = random_orthogonal(N, seed)
        x = (q * values) @ q.T
    else:  # random well-conditioned
        a = torch.randn(3 * N, N, generator=generator, dtype=torch.float64)
        x = a.T @ a / (3 * N)
    return 0.5 * (x + x.T) * 10.0**scale_exponent


KINDS = ["random", "identity", "zero", "rank1", "rank2", "rank5", "huge condition", "repeated"]


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=3),
    seed=st.integers(0, 2**16),
    scale_exponent=st.sampled_from([-12, -6, 0, 3]),
    dtype=st.sampled_from([torch.float32, torch.float64]),
)
def test_spdnet_forward_backward_never_nan(kinds, seed, scale_exponent, dtype):
    torch.manual_seed(seed)
    net = SPDNet([N, 6, 4, 3], dtype=dtype)
    x = torch.stack([adversarial_input(k, seed + i, scale_exponent) for i, k in enumerate(kinds)])
    x = x.to(dtype).requires_grad_(True)
    out = net(x)
    assert torch.isfinite(out).all()
    (out * random_symmetric(3, seed, dtype)).sum().backward()
    assert torch.isfinite(x.grad).all()
    for bimap in net.bimap_layers:
        assert torch.isfinite(bimap.weight.grad).all()
    assert all(0.0 <= layer.last_lifted_fraction <= 1.0 for layer in net.reeig_layers)
