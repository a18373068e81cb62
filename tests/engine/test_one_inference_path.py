"""evaluate and predict pose the same images through one predictor: the poses both write are the network's
eager forward on the images resized and normalised by hand, de-normalised with the checkpoint's statistics."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from cov2pose.cli import main
from cov2pose.data.results import read_results_csv

# the untrained checkpoint's normaliser and input size (tests/engine/conftest.py)
T_MIN, T_RANGE, INPUT_SIZE = np.array([-100.0, -100.0, 200.0]), np.array([200.0, 200.0, 400.0]), (64, 96)


def _by_hand(model, paths) -> tuple[np.ndarray, np.ndarray]:
    """R (N, 3, 3), t (N, 3) in mm of ``model`` on the image files, without the engine's code."""
    images = np.stack([np.array(Image.open(p).convert("RGB")) for p in paths])
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0
    x = F.interpolate(x, size=INPUT_SIZE, mode="bilinear", align_corners=False, antialias=True)
    mean, std = (
        torch.tensor(v, dtype=torch.float32).view(1, 3, 1, 1)
        for v in (model.backbone.mean, model.backbone.std)
    )
    with torch.no_grad():
        out = model((x - mean) / std)
    return out["R"].double().numpy(), out["t"].double().numpy() * T_RANGE + T_MIN


def _poses(rows) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    return {row["im_id"]: (row["R"], row["t"]) for row in rows}


def test_evaluate_and_predict_write_the_networks_poses(untrained_checkpoint, tiny_dataset, tmp_path):
    from cov2pose.engine.checkpoint import load_pose_model

    rgb = tiny_dataset / "test" / "000000" / "rgb"
    paths = sorted(rgb.glob("*.png"))
    assert main(["evaluate", str(untrained_checkpoint), "--data", str(tiny_dataset), "--out",
                 str(tmp_path / "eval"), "--batch-size", "4", "--num-vis", "0"]) == 0  # fmt: skip
    assert main(["predict", str(untrained_checkpoint), str(rgb), "--out", str(tmp_path / "p.csv"),
                 "--batch-size", "3"]) == 0  # fmt: skip
    evaluated = read_results_csv(tmp_path / "eval" / "results.csv")
    predicted = _poses(read_results_csv(tmp_path / "p.csv"))
    assert {row["scene_id"] for row in evaluated} == {0} and len(evaluated) == len(paths) == 6
    evaluated = _poses(evaluated)
    assert sorted(evaluated) == sorted(predicted) == [int(p.stem) for p in paths]

    model, _ = load_pose_model(untrained_checkpoint)
    R_ref, t_ref = _by_hand(model, paths)
    for i, path in enumerate(paths):
        for R, t in (evaluated[int(path.stem)], predicted[int(path.stem)]):
            np.testing.assert_allclose(R, R_ref[i], rtol=0, atol=1e-5)
            np.testing.assert_allclose(t, t_ref[i], rtol=1e-5, atol=1e-3)
    assert np.ptp(t_ref, axis=0).max() > 1e-3  # the images give different poses: a mix-up would show


def test_a_batch_of_images_and_of_network_inputs_give_the_same_poses(untrained_checkpoint, tiny_dataset):
    from cov2pose.engine.inference.prediction import PosePredictor

    paths = sorted((tiny_dataset / "test" / "000000" / "rgb").glob("*.png"))[:3]
    images = [np.array(Image.open(p).convert("RGB")) for p in paths]
    predictor = PosePredictor(untrained_checkpoint)
    from_images = predictor.predict_poses(images)
    from_inputs = predictor.predict_poses(torch.stack([predictor.to_input(im) for im in images]))
    R_ref, t_ref = _by_hand(predictor.model, paths)
    for poses in (from_images, from_inputs, predictor.predict_poses(np.stack(images))):
        np.testing.assert_allclose(poses.R, R_ref, rtol=0, atol=1e-5)
        np.testing.assert_allclose(poses.t, t_ref, rtol=1e-5, atol=1e-3)
        assert poses.valid.shape == (3,) and poses.seconds_per_image > 0
