"""Validation curves of the duck's variants of the shipped recipe (translation weight 3), epoch by epoch.

    python docs/results/benchmark_round4/levers/plot_levers.py

reads the Lightning CSV logs committed next to this file (training_log_VARIANT.csv) and round 4's duck
(../training_log_obj000001.csv, rendered 2026-12-19) and writes levers.png: validation ADD(-S), rotation
and translation error per epoch (`cov2pose.viz.plot_validation_by_epoch`). Every run has the same 8-epoch
cosine schedule, so the epochs compare.
"""

from __future__ import annotations

from pathlib import Path

from cov2pose.viz import plot_validation_by_epoch

HERE = Path(__file__).parent
CURVES = {
    "SPD head, weight 3 (round 4: rendered 2026-12-19)": HERE.parent / "training_log_obj000001.csv",
    "SPD head, weight 3 (rendered 2026-12-22)": HERE / "training_log_tw3.csv",
    "SPD head, loss.translation_weight=6": HERE / "training_log_tw6.csv",
    "SPD head, weight 3, trainer.batch_size=16": HERE / "training_log_b16.csv",
    "GAP + MLP control, weight 3": HERE / "training_log_gap_tw3.csv",
}

if __name__ == "__main__":
    print(
        "wrote",
        plot_validation_by_epoch(
            CURVES,
            HERE / "levers.png",
            title="cov2pose benchmark, duck, seed 0, 8 epochs, three trainable stages",
        ),
    )
