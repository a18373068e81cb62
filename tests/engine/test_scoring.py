"""`cov2pose score`: a results CSV scored on a BOP split without a model — the true poses score full marks,
a missing estimate is a miss, the best-scored duplicate is the one scored, and evaluate's own numbers come
back from its results.csv (the scorer reads the ground truth from the scene files, not the dataset class)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cov2pose.cli import main
from cov2pose.data.bop_io import load_scene
from cov2pose.data.results import read_results_csv, write_results_csv
from cov2pose.engine.inference.scoring import score_results


def _true_rows(root) -> list[dict]:
    scene = load_scene(root / "test" / "000000")
    return [
        {"scene_id": 0, "im_id": i.im_id, "obj_id": i.obj_id, "score": 1.0, "R": i.R, "t": i.t, "time": -1.0}
        for i in scene.instances
    ]


def test_the_true_poses_score_full_marks(depth_dataset, tmp_path):
    write_results_csv(tmp_path / "true.csv", _true_rows(depth_dataset))
    metrics = score_results(tmp_path / "true.csv", depth_dataset)
    assert set(metrics["per_object"]) == {"1", "2"} and metrics["ar_targets"] == 6
    for scores in (*metrics["per_object"].values(), metrics["mean"]):
        assert scores["add(-s)"] == 100.0 and scores["ar"] == 100.0
        assert scores["rotation_error_deg_mean"] == pytest.approx(0.0, abs=1e-9)
    assert metrics["per_object"]["2"]["symmetric"] and not metrics["per_object"]["1"]["symmetric"]
    assert metrics["estimates_not_scored"] == 0


def test_a_missing_estimate_is_a_miss_and_other_objects_are_left_out(depth_dataset):
    rows = _true_rows(depth_dataset)
    duck = [r for r in rows if r["obj_id"] == 1]
    shifted = {**duck[0], "t": duck[0]["t"] + [0.0, 0.0, 1000.0]}  # a metre deeper: fails every recall
    metrics = score_results([shifted, *duck[1:2]], depth_dataset, objects=[1])
    scores = metrics["per_object"]["1"]
    assert set(metrics["per_object"]) == {"1"} and scores["count"] == 2 and scores["targets_missed"] == 1
    assert scores["add(-s)"] == pytest.approx(100.0 / 3) and scores["ar_mssd"] == pytest.approx(100.0 / 3)
    assert scores["translation_error_mm_mean"] == pytest.approx(500.0)  # over the two estimates scored
    assert score_results(rows, depth_dataset, objects=[1])["estimates_not_scored"] == 3  # the cup's


def test_of_two_estimates_for_one_target_the_higher_scored_counts(depth_dataset):
    duck = [r for r in _true_rows(depth_dataset) if r["obj_id"] == 1]
    wrong = {**duck[0], "t": duck[0]["t"] + [300.0, 0.0, 0.0]}
    best_wrong = score_results([{**wrong, "score": 0.9}, {**duck[0], "score": 0.5}, *duck[1:]], depth_dataset)
    best_right = score_results([{**wrong, "score": 0.4}, {**duck[0], "score": 0.5}, *duck[1:]], depth_dataset)
    assert best_wrong["per_object"]["1"]["add(-s)"] == pytest.approx(200.0 / 3)
    assert best_right["per_object"]["1"]["add(-s)"] == 100.0
    assert best_wrong["per_object"]["2"]["add(-s)"] == 0.0  # the cup: no estimate, three misses


def test_evaluates_own_results_score_the_same(command_argv, tiny_dataset, tmp_path):
    """evaluate's metrics.json from the dataset class's samples; score_results from its results.csv and
    the scene files: the same numbers."""
    out = tmp_path / "eval"
    assert main(command_argv("evaluate", out, "--no-progress")) == 0
    evaluated = json.loads((out / "metrics.json").read_text())["per_object"]["1"]
    scored = score_results(out / "results.csv", tiny_dataset, objects=[1])["per_object"]["1"]
    keys = ["add(-s)", "auc_add(-s)", "rotation_error_deg_mean", "translation_error_mm_median", "ar_mspd"]
    assert {k: scored[k] for k in keys} == pytest.approx({k: evaluated[k] for k in keys})
    assert scored["count"] == evaluated["count"] == len(read_results_csv(out / "results.csv"))


def test_the_score_command_writes_metrics_and_a_report(depth_dataset, tmp_path, capsys, one_line_error):
    rows = _true_rows(depth_dataset)
    write_results_csv(tmp_path / "est.csv", [r for r in rows if r["obj_id"] == 2])
    out = tmp_path / "scored"
    assert main(["score", str(tmp_path / "est.csv"), "--data", str(depth_dataset), "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["per_object"]["1"]["add(-s)"] == 0.0 and metrics["per_object"]["2"]["add(-s)"] == 100.0
    assert np.isclose(metrics["mean"]["add(-s)"], 50.0)
    report = (out / "report.md").read_text()
    assert "| 1 | 0 | - / - | - / - | - |" in report and "Estimates scored:" in report
    assert "obj 2: add(-s) 100.0" in capsys.readouterr().out
    bad = [
        "score",
        str(tmp_path / "est.csv"),
        "--data",
        str(depth_dataset),
        "--out",
        str(out),
        "--objects",
        "x",
    ]
    assert main(bad) == 2 and "--objects 'x': expected comma-separated object ids" in one_line_error("score")
    unknown = [*bad[:-1], "7"]
    assert main(unknown) == 2 and "objects [7]: not in" in one_line_error("score")
