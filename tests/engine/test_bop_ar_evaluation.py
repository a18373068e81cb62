"""evaluate's BOP AR on generated BOP data: the true poses score 100, known shifts the hand-counted recall,
datasets without depth report VSD as unavailable, and evaluate / its CLI carry AR beside ADD(-S)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cov2pose.cli import main
from cov2pose.data.bop import BOPObjectDataset
from cov2pose.engine.inference.bop_ar import object_recall_counts


def _truth(root, obj_id: int):
    dataset = BOPObjectDataset(root, "test", obj_id, min_visib_fract=0.0)
    R, t = dataset.poses()
    return [(s, i) for s, i, _ in dataset.keys()], R, t


def _diameter(root, obj_id: int) -> float:
    return json.loads((root / "models" / "models_info.json").read_text())[str(obj_id)]["diameter"]


@pytest.mark.parametrize("obj_id", [1, 2])
def test_the_true_poses_score_full_recall(depth_dataset, obj_id):
    keys, R, t = _truth(depth_dataset, obj_id)
    counts, reason = object_recall_counts(depth_dataset, "test", obj_id, keys, R, t, np.ones(len(R)))
    assert reason is None and counts.targets == 3
    assert counts.scores() == {"ar_vsd": 100.0, "ar_mssd": 100.0, "ar_mspd": 100.0, "ar": 100.0}


def test_a_shift_along_x_gives_the_hand_counted_mssd_and_mspd_recall(depth_dataset):
    keys, R, t = _truth(depth_dataset, 1)
    diameter = _diameter(depth_dataset, 1)
    d = 0.07 * diameter  # below every MSSD threshold but 0.05: 9 of 10
    counts, _ = object_recall_counts(depth_dataset, "test", 1, keys, R, t + [d, 0, 0], np.ones(len(R)))
    assert counts.scores()["ar_mssd"] == pytest.approx(90.0)
    # MSPD of an x shift: fx d / (nearest model point's depth), in pixels of a 640 px wide image
    from cov2pose.data.bop_io import load_model_points, load_scene

    points = load_model_points(depth_dataset, 1)
    K = load_scene(depth_dataset / "test" / "000000").cam_K
    mspd = np.array([K[i][0, 0] * d / (points @ R[n].T + t[n])[:, 2].min() for n, (_, i) in enumerate(keys)])
    expected = 100.0 * np.mean([(mspd * 640 / 128 < th).mean() for th in np.arange(5, 51, 5)])
    assert counts.scores()["ar_mspd"] == pytest.approx(expected)
    assert 0.0 < counts.scores()["ar_vsd"] < 100.0


def test_a_missing_estimate_is_a_miss(depth_dataset):
    keys, R, t = _truth(depth_dataset, 2)
    counts, _ = object_recall_counts(depth_dataset, "test", 2, keys[1:], R[1:], t[1:], np.ones(2))
    assert counts.targets == 3
    assert counts.scores() == pytest.approx({f"ar{k}": 200.0 / 3 for k in ("", "_vsd", "_mssd", "_mspd")})
    none, _ = object_recall_counts(depth_dataset, "test", 2, [], R[:0], t[:0], np.ones(0))
    assert none.targets == 3 and none.scores() == {f"ar{k}": 0.0 for k in ("", "_vsd", "_mssd", "_mspd")}


def test_without_depth_vsd_is_unavailable_and_mssd_mspd_are_scored(tiny_dataset):
    keys, R, t = _truth(tiny_dataset, 1)
    counts, reason = object_recall_counts(tiny_dataset, "test", 1, keys, R, t, np.ones(len(R)))
    assert "no depth/" in reason
    assert counts.scores() == {"ar_mssd": 100.0, "ar_mspd": 100.0}


def test_evaluate_reports_ar_beside_add(command_argv, tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(command_argv("evaluate", out, "--no-progress")) == 0
    printed = capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    per_object = metrics["per_object"]["1"]
    for scores in (per_object, metrics["mean"]):
        assert 0.0 <= scores["ar_mssd"] <= 100.0 and 0.0 <= scores["ar_mspd"] <= 100.0
        assert "ar" not in scores and "ar_vsd" not in scores
    assert "depth" in metrics["vsd_unavailable"] and metrics["ar_targets"] == per_object["count"]
    report = (out / "report.md").read_text()
    assert "| ADD(-S) |" in report and "| AR | AR_VSD | AR_MSSD | AR_MSPD |" in report
    assert "VSD (and so AR) unavailable" in report
    assert "ar_mssd" in printed and "VSD and AR unavailable" in printed


def test_evaluate_metrics_add_skips_ar_and_unknown_names_are_refused(command_argv, one_line_error, tmp_path):
    out = tmp_path / "eval"
    assert main(command_argv("evaluate", out, "--no-progress", "--metrics", "add")) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert "ar_mssd" not in metrics["mean"] and "Average Recall" not in (out / "report.md").read_text()
    assert main(command_argv("evaluate", tmp_path / "other", "--metrics", "add,vsdd")) == 2
    assert "--metrics" in one_line_error("evaluate")
