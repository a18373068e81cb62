from __future__ import annotations

import numpy as np
import pytest

from cov2pose.viz import (
    plot_accuracy_curves,
    plot_training_curves,
    plot_validation_by_epoch,
    read_metrics_csv,
    read_resumed_metrics_csvs,
    validation_by_epoch,
)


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


def test_a_resumed_runs_versions_join_where_the_resumed_one_starts(tmp_path):
    first, second = tmp_path / "v0.csv", tmp_path / "v1.csv"
    # interrupted at step 7 of an epoch that began at step 5; the resumed run redoes it from step 5
    first.write_text(
        "epoch,step,train/loss,val/add_s\n" + "".join(f"0,{s},{s},\n" for s in range(8)) + "0,4,,40\n"
    )
    second.write_text(
        "epoch,step,train/loss,val/add_s\n" + "".join(f"1,{s},{100 + s},\n" for s in range(5, 10))
    )
    series = read_resumed_metrics_csvs([first, second])
    assert series["train/loss"] == [(s, float(s)) for s in range(5)] + [(s, 100.0 + s) for s in range(5, 10)]
    assert series["val/add_s"] == [(4, 40.0)]  # kept: logged before the resumed run's first step
    out = plot_training_curves([first, second], tmp_path / "curves.png")
    assert out.stat().st_size > 5000
    # a later run that starts again from step 0 replaces the earlier one entirely
    assert read_resumed_metrics_csvs([second, first])["train/loss"] == read_metrics_csv(first)["train/loss"]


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


def test_validation_by_epoch_lists_one_value_per_validation(tmp_path):
    csv_path = tmp_path / "metrics.csv"
    _write_metrics(csv_path)  # validations at steps 4 and 9: ADD(-S) 10 * step, loss 0.5 / (step + 1)
    curves = validation_by_epoch(csv_path, ["val/add_s", "val/loss"])
    assert curves == {"val/add_s": [40.0, 90.0], "val/loss": [0.1, 0.05]}
    with pytest.raises(ValueError, match=r"metrics.csv: no val/rotation_error_deg"):
        validation_by_epoch(csv_path, ["val/add_s", "val/rotation_error_deg"])


def test_validation_by_epoch_png_of_two_runs(tmp_path):
    first, second = tmp_path / "a.csv", tmp_path / "b.csv"
    _write_metrics(first)
    _write_metrics(second)
    panels = {"val/add_s": "ADD(-S)", "val/loss": "loss"}
    out = plot_validation_by_epoch({"a": first, "b": second}, tmp_path / "v.png", panels, title="t")
    assert out.stat().st_size > 5000
