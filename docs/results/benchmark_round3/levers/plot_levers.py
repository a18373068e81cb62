"""Validation curves of the duck's recipe variants against the round-3 recipe, epoch by epoch.

    python docs/results/benchmark_round3/levers/plot_levers.py

reads the Lightning CSV logs committed next to this file (training_log_VARIANT.csv) and the round-3 duck's
(../training_log_obj000001.csv) and writes levers.png: validation ADD(-S), rotation and translation error
per epoch. Every variant has the same 8-epoch cosine schedule, so the epochs are comparable.
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent
CURVES = {
    "round 3 (SPD head, translation weight 1)": HERE.parent / "training_log_obj000001.csv",
    "SPD head, loss.translation_weight=3": HERE / "training_log_tw3.csv",
    "GAP + MLP control (translation weight 1)": HERE / "training_log_gap.csv",
}
PANELS = {
    "val/add_s": "validation ADD(-S) %",
    "val/rotation_error_deg": "rotation error (deg)",
    "val/translation_error": "translation error (mm)",
}


def validation_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [row for row in csv.DictReader(f) if row.get("val/add_s")]


def plot(curves: dict[str, Path], out: Path, title: str) -> None:
    """Validation ADD(-S), rotation and translation error per epoch of each labelled CSV log, into ``out``."""
    fig, axes = plt.subplots(1, len(PANELS), figsize=(13, 3.8))
    for label, path in curves.items():
        if not path.is_file():
            continue
        rows = validation_rows(path)
        epochs = [int(r["epoch"]) + 1 for r in rows]
        for ax, key in zip(axes, PANELS, strict=True):
            ax.plot(epochs, [float(r[key]) for r in rows], marker="o", label=label)
    for ax, panel_title in zip(axes, PANELS.values(), strict=True):
        ax.set_xlabel("epoch (10,800 training images each)")
        ax.set_title(panel_title)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main() -> None:
    plot(CURVES, HERE / "levers.png", "cov2pose benchmark, duck, seed 0, 8 epochs, the same cached features")


if __name__ == "__main__":
    main()
