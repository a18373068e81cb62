"""Validation curves of the duck's recipe variants against the round-3 recipe, epoch by epoch.

    python docs/results/benchmark_round3/levers/plot_levers.py

reads the Lightning CSV logs committed next to this file (training_log_VARIANT.csv) and the round-3 duck's
(../training_log_obj000001.csv) and writes levers.png: validation ADD(-S), rotation and translation error
per epoch. Every variant has the same 8-epoch cosine schedule, so the epochs are comparable.
"""

from __future__ import annotations

from pathlib import Path

from cov2pose.viz import plot_validation_by_epoch

HERE = Path(__file__).parent
CURVES = {
    "round 3 (SPD head, translation weight 1)": HERE.parent / "training_log_obj000001.csv",
    "SPD head, loss.translation_weight=3": HERE / "training_log_tw3.csv",
    "GAP + MLP control (translation weight 1)": HERE / "training_log_gap.csv",
}

if __name__ == "__main__":
    print(
        "wrote",
        plot_validation_by_epoch(
            CURVES,
            HERE / "levers.png",
            title="cov2pose benchmark, duck, seed 0, 8 epochs, the same cached features",
        ),
    )
