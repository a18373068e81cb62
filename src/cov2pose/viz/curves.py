"""Plots people look at: training curves from Lightning's CSV log and ADD(-S) accuracy-threshold curves."""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np


def pyplot():
    """matplotlib.pyplot on the Agg backend: figures are written to files, no display is needed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: float | None = None) -> Path:
    """Lay out ``fig``, write it to ``path`` (its folder created) and close it; returns the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    from cov2pose._files import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path


def read_metrics_csv(path: str | Path) -> dict[str, list[tuple[int, float]]]:
    """Lightning CSVLogger ``metrics.csv`` as {metric: [(step, value), ...]} (empty cells skipped)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: metrics CSV not found")
    series: dict[str, list[tuple[int, float]]] = defaultdict(list)
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            step = int(float(row.get("step") or 0))
            for key, value in row.items():
                if key in ("step", "epoch") or value in (None, ""):
                    continue
                try:
                    series[key].append((step, float(value)))
                except ValueError:
                    continue
    return dict(series)


def read_resumed_metrics_csvs(paths: Sequence[str | Path]) -> dict[str, list[tuple[int, float]]]:
    """The ``metrics.csv`` files of one run in the order they were written (a resumed run logs a new
    version): each file's points from the first step of the next file on are dropped (the interrupted
    epoch, which the resumed run did again from its last checkpoint)."""
    parts = [read_metrics_csv(p) for p in paths]
    first_steps = [
        min((s for points in part.values() for s, _ in points), default=math.inf) for part in parts
    ]
    merged: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for i, series in enumerate(parts):
        cut = min(first_steps[i + 1 :], default=math.inf)
        for key, points in series.items():
            merged[key] += [(step, value) for step, value in points if step < cut]
    return {key: points for key, points in merged.items() if points}


def plot_training_curves(
    metrics_csv: str | Path | Sequence[str | Path], out_png: str | Path, title: str | None = None
) -> Path:
    """Loss parts, validation loss and ADD(-S), learning rates and ReEig lifted fractions over steps, from one
    ``metrics.csv`` or from the versions of a resumed run (:func:`read_resumed_metrics_csvs`)."""
    plt = pyplot()
    paths = [metrics_csv] if isinstance(metrics_csv, (str, Path)) else list(metrics_csv)
    series = read_resumed_metrics_csvs(paths)
    panels = [
        ("loss", [k for k in series if k.startswith("train/") and not k.endswith("_step")], "log"),
        ("validation", [k for k in series if k.startswith("val/") and "add" not in k], "log"),
        ("ADD(-S) [%]", [k for k in series if k.startswith("val/") and "add" in k], "linear"),
        ("learning rate", [k for k in series if k.startswith("lr/")], "log"),
        ("ReEig lifted fraction", [k for k in series if k.startswith("reeig/")], "linear"),
    ]
    panels = [p for p in panels if p[1]]
    if not panels:
        raise ValueError(f"{paths[-1]}: no train/, val/, lr/ or reeig/ metrics to plot")
    cols = min(3, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.3 * rows), squeeze=False)
    for ax, (name, keys, scale) in zip(axes.flat, panels, strict=False):
        for key in sorted(keys):
            steps, values = zip(*series[key], strict=True)
            positive = scale == "log" and min(values) > 0
            ax.plot(steps, values, label=key, marker="." if len(steps) < 30 else None)
            if positive:
                ax.set_yscale("log")
        ax.set_title(name)
        ax.set_xlabel("step")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    return save_figure(fig, out_png, dpi=110)


VALIDATION_PANELS = {
    "val/add_s": "validation ADD(-S) %",
    "val/rotation_error_deg": "rotation error (deg)",
    "val/translation_error": "translation error (mm)",
}


def validation_by_epoch(metrics_csv: str | Path, keys: Sequence[str]) -> dict[str, list[float]]:
    """{key: [value at the 1st validation, 2nd, ...]} from a Lightning ``metrics.csv`` (one validation an
    epoch in cov2pose's training, so the list index is the epoch); a key the log lacks is an error."""
    series = read_metrics_csv(metrics_csv)
    missing = [key for key in keys if key not in series]
    if missing:
        raise ValueError(f"{metrics_csv}: no {', '.join(missing)} in this metrics CSV")
    return {key: [value for _, value in series[key]] for key in keys}


def plot_validation_by_epoch(
    runs: Mapping[str, str | Path],
    out_png: str | Path,
    panels: Mapping[str, str] = VALIDATION_PANELS,
    title: str | None = None,
) -> Path:
    """Runs of one schedule side by side: one panel per validation metric (``panels``: key -> panel title),
    one line per run (``runs``: label -> its ``metrics.csv``), over epochs."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.4 * len(panels), 3.8), squeeze=False)
    for label, path in runs.items():
        curves = validation_by_epoch(path, list(panels))
        for ax, key in zip(axes.flat, panels, strict=True):
            ax.plot(range(1, len(curves[key]) + 1), curves[key], marker="o", label=label)
    for ax, panel_title in zip(axes.flat, panels.values(), strict=True):
        ax.set_xlabel("epoch")
        ax.set_title(panel_title)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, out_png, dpi=110)


def plot_accuracy_curves(
    relative_errors: Mapping[str, Sequence[float]],
    out_png: str | Path,
    max_fraction: float = 0.3,
    title: str = "ADD(-S) accuracy vs threshold",
) -> Path:
    """Fraction of poses whose ADD(-S) error is below a threshold (x: threshold / diameter), per object.

    ``relative_errors`` maps a label to ADD(-S) errors divided by the object diameter; the paper's metric is
    the curve's value at 0.1 (marked).
    """
    plt = pyplot()
    thresholds = np.linspace(0.0, max_fraction, 301)
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for label, values in relative_errors.items():
        errors = np.asarray(values, dtype=np.float64)
        if errors.size == 0:
            continue
        accuracy = (errors[None, :] < thresholds[:, None]).mean(axis=1) * 100.0
        ax.plot(thresholds, accuracy, label=f"{label} ({(errors < 0.1).mean() * 100:.1f}% @ 0.1d)")
    ax.axvline(0.1, color="grey", linestyle="--", linewidth=1)
    ax.set_xlabel("threshold / object diameter")
    ax.set_ylabel("correct poses [%]")
    ax.set_ylim(0, 100)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save_figure(fig, out_png, dpi=110)
