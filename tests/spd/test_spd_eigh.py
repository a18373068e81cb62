"""symmetric_eigh: retries failing matrices with a tiny symmetric jitter, never returns NaN silently."""

from __future__ import annotations

import pytest
import torch
from spd_testing import with_spectrum

from cov2pose.spd import EighConvergenceError, reeig, symmetric_eigh

REAL_EIGH = torch.linalg.eigh


def failing_eigh(fail_times: int, mode: str = "raise"):
    calls = {"count": 0}

    def eigh(x, *args, **kwargs):
        calls["count"] += 1
        if calls["count"] <= fail_times:
            if mode == "raise":
                raise torch.linalg.LinAlgError("linalg.eigh: The algorithm failed to converge (simulated)")
            values, vectors = REAL_EIGH(x, *args, **kwargs)
            return torch.full_like(values, float("nan")), vectors
        return REAL_EIGH(x, *args, **kwargs)

    return eigh, calls


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_failure_is_retried_and_result_is_accurate(monkeypatch, mode):
    x = torch.stack([with_spectrum([1.0, 2.0, 3.0], seed=s) for s in range(3)])
    expected = REAL_EIGH(x)[0]
    # the batched call fails, then the first matrix fails once more on its own and needs jitter
    fake, calls = failing_eigh(fail_times=2, mode=mode)
    monkeypatch.setattr(torch.linalg, "eigh", fake)
    values, vectors = symmetric_eigh(x)
    assert calls["count"] >= 4
    torch.testing.assert_close(values, expected, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close((vectors * values.unsqueeze(-2)) @ vectors.mT, x, rtol=1e-9, atol=1e-9)


def test_persistent_failure_raises_clear_error(monkeypatch):
    fake, _ = failing_eigh(fail_times=10**6)
    monkeypatch.setattr(torch.linalg, "eigh", fake)
    with pytest.raises(EighConvergenceError, match="did not converge"):
        reeig(torch.zeros(4, 4), use_shortcut=False)
