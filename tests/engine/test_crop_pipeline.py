"""The object-centred crops through the product: `cov2pose crop`, then `train` and `evaluate` unchanged, then
`crop --uncrop`: the results CSV back in the source images is the crop model's poses in the source cameras."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cov2pose.cli import main
from cov2pose.data.results import read_results_csv


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    from cov2pose.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("crop_pipeline") / "data"
    generate_dataset(
        root, objects=["duck"], width=128, height=96, occluders=1, progress=False, n_train=12, n_test=3,
        preview=False,
    )  # fmt: skip
    return root


@pytest.fixture(scope="module")
def trained(source, tmp_path_factory):
    """The duck's ground-truth crops (train_pbr and test) and a model trained on them for one epoch."""
    base = tmp_path_factory.mktemp("crop_run")
    crops, run = base / "crops", base / "run"
    assert main(["crop", str(source), str(crops), "--objects", "1", "--size", "64", "--no-progress"]) == 0
    overrides = [f"data.root={crops}", "data.objects=[1]", "model.pretrained=false",
                 "model.input_size=[64,64]", "trainer.max_epochs=1", "trainer.batch_size=4",
                 f"trainer.out_dir={run}", "trainer.progress_bar=false"]  # fmt: skip
    assert main(["train", "demo", *overrides]) == 0
    return crops, run


def test_crops_train_evaluate_and_map_back(source, trained, tmp_path):
    crops, run = trained
    ev = tmp_path / "eval"
    assert main(["evaluate", str(run), "--data", str(crops), "--split", "test", "--out", str(ev)]) == 0
    metrics = json.loads((ev / "metrics.json").read_text())
    assert np.isfinite(metrics["per_object"]["1"]["rotation_error_deg_mean"])
    assert metrics["crop_boxes"].startswith("bbox_visib") and "ground truth" in metrics["crop_boxes"]
    assert "the test boxes: bbox_visib" in (ev / "report.md").read_text()
    assert main(["crop", str(source), str(crops), "--uncrop", str(ev / "results.csv")]) == 0
    cropped, back = read_results_csv(ev / "results.csv"), read_results_csv(ev / "results_uncropped.csv")
    assert len(back) == len(cropped) == 3
    provenance = json.loads((crops / "test" / "000000" / "crop_scene_info.json").read_text())
    for row, src in zip(cropped, back, strict=True):
        entry = provenance[str(row["im_id"])]
        R_v = np.asarray(entry["R_v"]).reshape(3, 3)
        assert src["im_id"] == entry["im_id"] and src["scene_id"] == row["scene_id"]
        np.testing.assert_allclose(R_v @ src["R"], row["R"], atol=1e-9)
        np.testing.assert_allclose(R_v @ src["t"], row["t"], atol=1e-6)
    assert (
        main(["crop", str(source), str(crops), "--uncrop", str(ev / "results.csv")]) == 2
    )  # never overwrites


def test_targets_a_detector_missed_fail_every_recall_of_the_evaluation(source, trained, tmp_path):
    """Test crops from a detections file that misses one of the three test images' duck, at the training
    crops' focal length: evaluate reports the detections and counts the miss among the AR targets."""
    crops, run = trained
    focal = json.loads((crops / "crop_info.json").read_text())["focal"]
    gt_info = json.loads((source / "test" / "000000" / "scene_gt_info.json").read_text())
    gt = json.loads((source / "test" / "000000" / "scene_gt.json").read_text())
    entries = [
        {"scene_id": 0, "image_id": int(im), "category_id": 1, "bbox": info[n]["bbox_visib"], "score": 1.0}
        for im, info in gt_info.items()
        for n, inst in enumerate(gt[im])
        if inst["obj_id"] == 1 and int(im) != 0
    ]
    (tmp_path / "det.json").write_text(json.dumps(entries))
    detected, ev, det = tmp_path / "detected", tmp_path / "eval", tmp_path / "det.json"
    assert main(["crop", str(source), str(detected), "--objects", "1", "--size", "64", "--splits", "test",
                 "--focal", str(focal), "--detections", str(det), "--no-progress"]) == 0  # fmt: skip
    assert main(["evaluate", str(run), "--data", str(detected), "--out", str(ev), "--no-progress"]) == 0
    metrics = json.loads((ev / "metrics.json").read_text())
    scores = metrics["per_object"]["1"]
    assert scores["count"] == 2 and scores["targets_missed"] == 1 and metrics["ar_targets"] == 3
    assert metrics["crop_boxes"].startswith("detections of")
    report = (ev / "report.md").read_text()
    assert "Targets without a detection" in report and "object 1: 1" in report


def test_a_missed_target_scales_each_recall_and_adds_to_the_ar_targets():
    """Closed forms: 3 of 4 estimates correct and 2 targets missed is 50%; AR counts gain 2 targets."""
    from cov2pose.engine.inference.bop_ar import RecallCounts
    from cov2pose.engine.inference.evaluation import RECALL_KEYS, count_missed_targets

    tp = {name: np.full(10, 3) for name in ("vsd", "mssd", "mspd")}
    result = {
        "scores": {**{k: 75.0 for k in RECALL_KEYS}, "count": 4, "rotation_error_deg_mean": 5.0},
        "ar_counts": RecallCounts(tp, 4),
    }
    count_missed_targets(result, 2)
    scores = result["scores"]
    assert all(scores[k] == pytest.approx(50.0) for k in RECALL_KEYS)
    assert scores["ar"] == pytest.approx(50.0) and result["ar_counts"].targets == 6
    assert scores["rotation_error_deg_mean"] == 5.0 and scores["targets_missed"] == 2


def test_a_whole_image_models_poses_become_the_crop_models_boxes(source, trained, tmp_path):
    """`cov2pose boxes` on a results CSV (here the true poses, standing in for a first-stage model): each box
    is the renderer's full-silhouette box (bbox_obj) within a pixel and a half, and `crop --detections` crops
    the three test images around them; `boxes` never overwrites its output."""
    from cov2pose.data.bop_io import load_scene
    from cov2pose.data.results import write_results_csv

    crops, _ = trained
    scene = load_scene(source / "test" / "000000")
    rows = [{"scene_id": 0, "im_id": i.im_id, "obj_id": i.obj_id, "score": 1.0, "R": i.R, "t": i.t}
            for i in scene.instances if i.obj_id == 1]  # fmt: skip
    csv, det = write_results_csv(tmp_path / "first_stage.csv", rows), tmp_path / "boxes.json"
    assert main(["boxes", str(csv), str(source), str(det)]) == 0
    entries = json.loads(det.read_text())
    gt_info = json.loads((source / "test" / "000000" / "scene_gt_info.json").read_text())
    assert len(entries) == len(rows) == 3
    for row, entry in zip(rows, entries, strict=True):
        assert entry["image_id"] == row["im_id"] and entry["category_id"] == 1
        rendered = gt_info[str(row["im_id"])][0]["bbox_obj"]
        np.testing.assert_allclose(entry["bbox"], rendered, atol=1.5)
    focal = json.loads((crops / "crop_info.json").read_text())["focal"]
    detected = tmp_path / "detected"
    assert main(["crop", str(source), str(detected), "--objects", "1", "--size", "64", "--splits", "test",
                 "--focal", str(focal), "--detections", str(det), "--no-progress"]) == 0  # fmt: skip
    info = json.loads((detected / "crop_info.json").read_text())
    assert info["box"]["test"].startswith("detections of") and info["targets_without_detection"] == {}
    assert len(list((detected / "test" / "000000" / "rgb").iterdir())) == 3
    assert main(["boxes", str(csv), str(source), str(det)]) == 2
