"""A network whose 6D output has no direction is reported, not passed off as a pose (issue 11: 8)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from cov2pose.cli import main
from cov2pose.data.results import read_results_csv
from cov2pose.engine.checkpoint import load_pose_model, read_card, save_pose_model


@pytest.fixture
def blind_checkpoint(untrained_checkpoint, tmp_path):
    """The untrained checkpoint with an all-zero backbone: constant features, a zero covariance, so the SPD
    head outputs eps * I and the 6D part of its Cholesky factor is zero."""
    model, _ = load_pose_model(untrained_checkpoint)
    with torch.no_grad():
        for p in model.backbone.parameters():
            p.zero_()
    return save_pose_model(tmp_path / "blind" / "best.safetensors", model, read_card(untrained_checkpoint))


def _assert_rotations(rows):
    for row in rows:
        R = np.asarray(row["R"])
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-6)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-6)


def test_evaluate_scores_fallback_rotations_zero_and_counts_them(
    blind_checkpoint, tiny_dataset, tmp_path, capsys
):
    out = tmp_path / "eval"
    argv = ["evaluate", str(blind_checkpoint), "--data", str(tiny_dataset), "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0
    assert "evaluate obj" not in capsys.readouterr().err  # --no-progress: no progress bar
    rows = read_results_csv(out / "results.csv")
    assert rows and all(row["score"] == 0.0 for row in rows)
    _assert_rotations(rows)
    scores = json.loads((out / "metrics.json").read_text())["per_object"]["1"]
    assert scores["degenerate_rotations"] == scores["count"] == len(rows)
    assert f"object 1: {len(rows)} of {len(rows)}" in (out / "report.md").read_text()


def test_predict_scores_fallback_rotations_zero_and_says_so(blind_checkpoint, tiny_dataset, tmp_path, capsys):
    out = tmp_path / "pred.csv"
    images = tiny_dataset / "test" / "000000" / "rgb"
    assert main(["predict", str(blind_checkpoint), str(images), "--out", str(out)]) == 0
    rows = read_results_csv(out)
    assert rows and all(row["score"] == 0.0 for row in rows)
    _assert_rotations(rows)
    assert f"{len(rows)} of {len(rows)} poses have a degenerate rotation" in capsys.readouterr().err


def test_a_working_network_scores_one(untrained_checkpoint, tiny_dataset, tmp_path):
    out = tmp_path / "eval"
    assert main(["evaluate", str(untrained_checkpoint), "--data", str(tiny_dataset), "--out", str(out)]) == 0
    assert all(row["score"] == 1.0 for row in read_results_csv(out / "results.csv"))
    assert json.loads((out / "metrics.json").read_text())["per_object"]["1"]["degenerate_rotations"] == 0
