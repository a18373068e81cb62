"""Area under the accuracy-threshold curve of ADD-S / ADD(-S) up to 10 cm (PoseCNN, Xiang et al. RSS'18).

Follows PoseCNN's VOCap (yuxng/posecnn-pytorch ``ycb_toolbox/ycb_plot.py``): the sorted distances below the
maximum threshold and their cumulative accuracies (misses count in the denominator) are integrated as a step
curve in which the accuracy reached at a distance holds back to the previous distance, and the last accuracy
holds up to the maximum threshold. For n poses this exceeds the exact integral of the empirical accuracy curve
by exactly (largest counted distance) / (n * max_threshold) * 100 points, which vanishes as n grows.
"""

from __future__ import annotations

import numpy as np


def vocap_auc(distances, max_threshold: float = 0.1) -> float:
    """AUC in percent of the accuracy-vs-threshold curve on [0, max_threshold].

    Args:
        distances: (N,) ADD-S or ADD(-S) errors in metres (BOP errors are in mm: divide by 1000).
            ``inf`` counts as a miss; NaN is rejected.
        max_threshold: the curve's upper end, metres (PoseCNN: 0.1 = 10 cm).
    """
    d = np.asarray(distances, dtype=np.float64).reshape(-1)
    if d.size == 0:
        raise ValueError("distances: expected at least one pose error")
    if np.any(np.isnan(d)) or np.any(d < 0):
        raise ValueError(
            "distances: expected non-negative errors (inf for a miss), got NaN or negative values"
        )
    if not (np.isfinite(max_threshold) and max_threshold > 0):
        raise ValueError(f"max_threshold={max_threshold}: expected a positive distance in metres")
    n = d.size
    d = np.sort(d)
    accuracy = np.arange(1, n + 1) / n
    kept = d <= max_threshold  # VOCap marks d > max as inf and drops it
    d, accuracy = d[kept], accuracy[kept]
    if d.size == 0:
        return 0.0
    rec = np.concatenate([[0.0], d, [max_threshold]])
    prec = np.concatenate([[0.0], accuracy, [accuracy[-1]]])
    prec = np.maximum.accumulate(prec)
    step = np.nonzero(rec[1:] != rec[:-1])[0] + 1
    area = np.sum((rec[step] - rec[step - 1]) * prec[step])
    return float(100.0 * area / max_threshold)
