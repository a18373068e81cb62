"""Bad input is refused before any long work, with an error that names it."""

from __future__ import annotations

import json
import pathlib
import shutil

import numpy as np
import pytest
import torch
from PIL import Image

from cov2pose.cli import main
from cov2pose.engine.inference.evaluation import evaluate
from cov2pose.engine.inference.prediction import predict
from cov2pose.engine.training.run import train


def _copy_dataset(src, dst):
    shutil.copytree(src, dst)
    return dst


def test_predict_refuses_wrong_image_size(untrained_checkpoint, tmp_path):
    path = tmp_path / "big.png"
    Image.fromarray(np.zeros((120, 160, 3), np.uint8)).save(path)
    with pytest.raises(
        ValueError, match=r"big.png: image is 160x120 \(WxH\) but the checkpoint was trained on 128x96"
    ):
        predict(untrained_checkpoint, [path], tmp_path / "out.csv", progress=False)
    assert not (tmp_path / "out.csv").exists()


@pytest.mark.parametrize("mode, channels", [("L", 1), ("RGBA", 4)])
def test_predict_refuses_wrong_channel_count(untrained_checkpoint, tmp_path, mode, channels):
    good = tmp_path / "a_good.png"
    Image.fromarray(np.zeros((96, 128, 3), np.uint8)).save(good)
    bad = tmp_path / "b_bad.png"
    Image.new(mode, (128, 96)).save(bad)
    with pytest.raises(ValueError, match=rf"b_bad.png: image has {channels} channel\(s\)"):
        predict(untrained_checkpoint, [good, bad], tmp_path / "out.csv", progress=False)
    assert not (tmp_path / "out.csv").exists()  # checked before the first image was processed


def test_predict_refuses_a_directory_without_images(untrained_checkpoint, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="empty: directory without images"):
        predict(untrained_checkpoint, [tmp_path / "empty"], tmp_path / "out.csv", progress=False)


def test_predict_cli_writes_poses(untrained_checkpoint, tiny_dataset, tmp_path, capsys):
    code = main(
        [
            "predict",
            str(untrained_checkpoint),
            str(tiny_dataset / "test" / "000000" / "rgb"),
            "--out",
            str(tmp_path / "p.csv"),
        ]
    )
    assert code == 0 and "wrote 6 poses" in capsys.readouterr().out


def test_dataset_without_K_is_refused_before_training(tiny_cfg, tiny_dataset, tmp_path):
    root = _copy_dataset(tiny_dataset, tmp_path / "noK")
    cam_file = root / "train_pbr" / "000000" / "scene_camera.json"
    cameras = json.loads(cam_file.read_text())
    for entry in cameras.values():
        del entry["cam_K"]
    cam_file.write_text(json.dumps(cameras))
    with pytest.raises(ValueError, match=r"scene_camera.json: scene 0, image 0: missing key 'cam_K'"):
        train(tiny_cfg(f"data.root={root}"))
    assert not (tmp_path / "run").exists() or not list((tmp_path / "run").rglob("*.safetensors"))


def test_checkpoint_of_another_object_is_refused(untrained_checkpoint, tiny_dataset, tmp_path):
    root = _copy_dataset(tiny_dataset, tmp_path / "other")
    info_file = root / "models" / "models_info.json"
    info = json.loads(info_file.read_text())
    info["1"]["diameter"] *= 2  # a different object under the same id
    info_file.write_text(json.dumps(info))
    with pytest.raises(ValueError, match="a different object under the same id"):
        evaluate(untrained_checkpoint, root, tmp_path / "eval", progress=False)
    info["2"] = info.pop("1")
    info_file.write_text(json.dumps(info))
    with pytest.raises(
        ValueError, match=r"checkpoint made for object 1, which .* does not have \(objects: \[2\]\)"
    ):
        evaluate(untrained_checkpoint, root, tmp_path / "eval", progress=False)
    assert not (tmp_path / "eval" / "metrics.json").exists()


def test_resume_from_another_objects_checkpoint_is_refused(untrained_checkpoint, tmp_path):
    import dataclasses

    from cov2pose.engine.checkpoint import DIGEST_KEY, lightning_checkpoint_digest, read_card
    from cov2pose.engine.training.run import check_resume_checkpoint

    path = tmp_path / "obj2.ckpt"
    ckpt = {
        "state_dict": {},
        "cov2pose": dataclasses.replace(read_card(untrained_checkpoint), obj_id=2).to_dict(),
    }
    torch.save({**ckpt, DIGEST_KEY: lightning_checkpoint_digest(ckpt)}, path)
    with pytest.raises(ValueError, match="made for object 2, not object 1"):
        check_resume_checkpoint(path, 1)


def test_train_cli_refuses_empty_object_list_and_unknown_backbone(capsys):
    assert main(["train", "lm", "data.objects=[]"]) == 2
    assert "data.objects=[]: expected a non-empty list" in capsys.readouterr().err
    assert main(["train", "lm", "model.backbone=efficientnet_b99"]) == 2
    assert "model.backbone='efficientnet_b99': unknown backbone" in capsys.readouterr().err


def test_evaluate_cli_refuses_pickled_code(tiny_dataset, tmp_path, capsys):
    marker = tmp_path / "pwned"

    class CreatesFile:
        def __reduce__(self):
            return (pathlib.Path.touch, (marker,))

    evil = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "payload": CreatesFile()}, evil)
    code = main(["evaluate", str(evil), "--data", str(tiny_dataset), "--out", str(tmp_path / "eval")])
    assert code == 2 and "refused to load" in capsys.readouterr().err
    assert not marker.exists()


def test_cli_prints_an_unreadable_image_as_one_line(untrained_checkpoint, tiny_dataset, tmp_path, capsys):
    root = _copy_dataset(tiny_dataset, tmp_path / "broken")
    first = sorted((root / "test" / "000000" / "rgb").glob("*.png"))[0]
    first.write_bytes(b"")  # a zero-byte PNG: the data layer raises ImageReadError, an OSError
    code = main(["evaluate", str(untrained_checkpoint), "--data", str(root), "--out", str(tmp_path / "eval")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("cov2pose evaluate: ") and first.name in err
    assert err.count("\n") == 1 and "Traceback" not in err
