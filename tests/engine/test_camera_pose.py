"""The same engine on camera poses: a Cambridge-Landmarks-format scene written by the test."""

from __future__ import annotations

import json

import numpy as np
from PIL import Image

from cov2pose.engine.inference.evaluation import evaluate
from cov2pose.engine.training.run import train


def _write_cambridge_scene(root, n_train=12, n_test=4, seed=0):
    rng = np.random.default_rng(seed)
    for split, n in (("train", n_train), ("test", n_test)):
        lines = ["Visual Landmark Dataset V1", "ImageFile, Camera Position [X Y Z W P Q R]", ""]
        for i in range(n):
            name = f"seq1/frame{i + (100 if split == 'test' else 0):05d}.png"
            (root / "seq1").mkdir(parents=True, exist_ok=True)
            Image.fromarray(rng.integers(0, 255, (96, 128, 3), dtype=np.uint8)).save(root / name)
            q = rng.normal(size=4)
            q = q / np.linalg.norm(q) * np.sign(q[0])
            c = rng.normal(size=3) * 5
            lines.append(f"{name} " + " ".join(f"{v:.6f}" for v in (*c, *q)))
        (root / f"dataset_{split}.txt").write_text("\n".join(lines) + "\n")


def test_cambridge_scene_trains_and_reports_posenet_errors(tiny_cfg, tmp_path):
    root = tmp_path / "KingsCollege"
    _write_cambridge_scene(root)
    cfg = tiny_cfg(
        f"data.root={root}",
        "data.kind=cambridge",
        "data.name=cambridge",
        "data.objects=[0]",
        "data.train_splits=[train]",
        "trainer.max_epochs=1",
    )
    [result] = train(cfg)
    assert result.status == "finished", result.message
    metrics = evaluate(result.run_dir, root, tmp_path / "eval", split="test", progress=False)
    scores = metrics["per_object"]["0"]
    assert scores["count"] == 4
    assert scores["median_translation_m"] >= 0.0 and 0.0 <= scores["median_rotation_deg"] <= 180.0
    written = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert written["kind"] == "cambridge" and "median_translation_m" in written["mean"]
    assert "median_translation_m" in (tmp_path / "eval" / "report.md").read_text()
