from __future__ import annotations

import numpy as np
import pytest

from cov2pose.metrics import vocap_auc


def _exact_integral_percent(d, max_threshold):
    """Direct numeric integration of the empirical accuracy curve acc(x) = #{d <= x} / n on [0, max]."""
    grid = np.linspace(0.0, max_threshold, 200_001)
    acc = np.searchsorted(np.sort(d), grid, side="right") / len(d)
    return 100.0 * np.trapezoid(acc, grid) / max_threshold


def _posecnn_style_loop(d, max_threshold):
    """Second implementation, written from PoseCNN's description: a loop over the sorted distances."""
    d = np.sort(np.where(np.asarray(d) > max_threshold, np.inf, d))
    n = len(d)
    area, prev_x, best = 0.0, 0.0, 0.0
    for k, x in enumerate(d, start=1):
        if not np.isfinite(x):
            break
        best = max(best, k / n)
        if x != prev_x:
            area += (x - prev_x) * best
            prev_x = x
    area += (max_threshold - prev_x) * best
    return 100.0 * area / max_threshold


def test_perfect_poses_score_100_and_hopeless_ones_0():
    assert vocap_auc(np.zeros(20)) == pytest.approx(100.0)
    assert vocap_auc(np.full(20, 0.5)) == 0.0
    assert vocap_auc([np.inf, np.inf]) == 0.0


def test_matches_direct_integration_up_to_its_closed_form_offset():
    rng = np.random.default_rng(0)
    for n in (7, 200):
        d = np.concatenate([rng.uniform(0, 0.1, n), rng.uniform(0.1, 0.3, n // 3)])
        auc = vocap_auc(d)
        exact = _exact_integral_percent(d, 0.1)
        offset = 100.0 * d[d <= 0.1].max() / (len(d) * 0.1)  # VOCap's right-endpoint step
        assert auc == pytest.approx(exact + offset, abs=2e-3)
        assert auc == pytest.approx(_posecnn_style_loop(d, 0.1), rel=1e-12)


def test_large_samples_converge_to_the_closed_form_of_a_uniform_error():
    # errors uniform on [0, 0.2]: half the poses within 10 cm, acc(x) = 5x, integral = 25%
    d = np.random.default_rng(1).uniform(0, 0.2, 100_000)
    assert vocap_auc(d) == pytest.approx(25.0, abs=0.3)


def test_other_threshold_and_single_pose():
    assert vocap_auc([0.02], max_threshold=0.05) == pytest.approx(100.0)  # reached at 0.02, held back to 0
    assert vocap_auc([0.05, 1.0], max_threshold=0.1) == pytest.approx(50.0)


def test_nan_negative_and_empty_are_rejected():
    with pytest.raises(ValueError, match="NaN"):
        vocap_auc([0.01, np.nan])
    with pytest.raises(ValueError, match="negative"):
        vocap_auc([-0.01])
    with pytest.raises(ValueError, match="at least one"):
        vocap_auc([])
