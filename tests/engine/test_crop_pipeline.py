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


def test_crops_train_evaluate_and_map_back(source, tmp_path):
    crops, run, ev = tmp_path / "crops", tmp_path / "run", tmp_path / "eval"
    assert main(["crop", str(source), str(crops), "--objects", "1", "--size", "64", "--no-progress"]) == 0
    overrides = [f"data.root={crops}", "data.objects=[1]", "model.pretrained=false",
                 "model.input_size=[64,64]", "trainer.max_epochs=1", "trainer.batch_size=4",
                 f"trainer.out_dir={run}", "trainer.progress_bar=false"]  # fmt: skip
    assert main(["train", "demo", *overrides]) == 0
    assert main(["evaluate", str(run), "--data", str(crops), "--split", "test", "--out", str(ev)]) == 0
    metrics = json.loads((ev / "metrics.json").read_text())
    assert np.isfinite(metrics["per_object"]["1"]["rotation_error_deg_mean"])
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
