from __future__ import annotations

import numpy as np
import pytest

from cov2pose.viz import plot_accuracy_curves, plot_training_curves, read_metrics_csv


def _write_metrics(path):
    lines = ["epoch,step,train/loss,val/loss,val/add_s,lr/euclidean,reeig/lifted_0"]
    for step in range(10):
        lines.append(f"0,{step},{1.0 / (step + 1)},,,{1e-4},")
        if step % 5 == 4:
            lines.append(f"0,{step},,{0.5 / (step + 1)},{10.0 * step},,{0.1}")
    path.write_text("\n".join(lines) + "\n")


def test_metrics_csv_is_read_per_metric(tmp_path):
    csv_path = tmp_path / "metrics.csv"
    _write_metrics(csv_path)
    series = read_metrics_csv(csv_path)
    assert len(series["train/loss"]) == 10
    assert series["val/add_s"] == [(4, 40.0), (9, 90.0)]


def test_training_curves_png(tmp_path):
    csv_path = tmp_path / "metrics.csv"
    _write_metrics(csv_path)
    out = plot_training_curves(csv_path, tmp_path / "curves.png", title="t")
    assert out.stat().st_size > 5000


def test_training_curves_without_metrics_is_an_error(tmp_path):
    csv_path = tmp_path / "metrics.csv"
    csv_path.write_text("epoch,step\n0,1\n")
    with pytest.raises(ValueError, match="no train/"):
        plot_training_curves(csv_path, tmp_path / "c.png")
    with pytest.raises(FileNotFoundError, match="missing.csv"):
        read_metrics_csv(tmp_path / "missing.csv")


def test_accuracy_curve_png(tmp_path):
    errors = {"obj 1": np.linspace(0, 0.2, 50)}
    out = plot_accuracy_curves(errors, tmp_path / "acc.png")
    assert out.stat().st_size > 5000
