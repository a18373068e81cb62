"""Train a few steps on a tiny generated dataset, evaluate, predict, resume; faults keep good checkpoints."""

from __future__ import annotations

import csv
import json
import os
import re
import signal

import lightning.pytorch as pl
import numpy as np
import pytest
import torch

from cov2pose.engine.checkpoint import load_state_dict, read_card
from cov2pose.engine.config import apply_overrides
from cov2pose.engine.inference.evaluation import evaluate
from cov2pose.engine.inference.prediction import predict
from cov2pose.engine.training.run import logged_versions, train
from cov2pose.viz import read_metrics_csv, read_resumed_metrics_csvs


def _test_images(root):
    return sorted((root / "test").glob("*/rgb/*.png"))


def _scene_K(root, split="train_pbr"):
    scene = sorted((root / split).iterdir())[0]
    cameras = json.loads((scene / "scene_camera.json").read_text())
    return np.asarray(next(iter(cameras.values()))["cam_K"]).reshape(3, 3)


def test_train_evaluate_predict(tiny_cfg, tiny_dataset, tmp_path):
    cfg = tiny_cfg()
    [result] = train(cfg)
    assert result.status == "finished", result.message
    card = read_card(result.best)
    info = json.loads((tiny_dataset / "models" / "models_info.json").read_text())["1"]
    assert card.obj_id == 1 and card.dataset == "synthetic"
    np.testing.assert_allclose(card.K, _scene_K(tiny_dataset))
    assert card.input_size == (64, 96) and card.image_size == (96, 128)
    assert card.diameter == pytest.approx(info["diameter"])
    assert card.symmetric is False
    assert set(card.normalizer) >= {"t_min", "t_range"}
    assert card.training_config["model"]["backbone"] == "efficientnet_lite0"
    assert (result.run_dir / "normalizer.json").is_file()
    assert (result.run_dir / "checkpoints" / "last.ckpt").is_file()

    # logs: loss parts, both learning rates, validation ADD(-S), ReEig lifted fractions; TensorBoard events
    [metrics_csv] = (result.run_dir / "logs" / "csv").glob("version_*/metrics.csv")
    header = next(csv.reader(metrics_csv.open()))
    for key in (
        "train/loss_step",
        "train/rotation_step",
        "train/translation_step",
        "train/regularizer_step",
        "val/loss",
        "val/add_s",
        "lr/stiefel",
        "lr/euclidean",
        "reeig/lifted_0",
    ):
        assert key in header, key
    assert list((result.run_dir / "logs" / "tensorboard").glob("version_*/events.out.tfevents.*"))
    assert (result.run_dir / "curves.png").is_file()

    out = tmp_path / "eval"
    metrics = evaluate(cfg.trainer.out_dir, tiny_dataset, out, progress=False)
    n_test = len(_test_images(tiny_dataset))
    rows = list(csv.reader((out / "results.csv").open()))
    assert rows[0] == ["scene_id", "im_id", "obj_id", "score", "R", "t", "time"] and len(rows) == n_test + 1
    written = json.loads((out / "metrics.json").read_text())
    assert written == metrics
    assert set(written["per_object"]) == {"1"} and 0.0 <= written["mean"]["add(-s)"] <= 100.0
    assert written["per_object"]["1"]["count"] == n_test
    assert "| ADD(-S) |" in (out / "report.md").read_text()
    assert list((out / "vis").glob("obj000001_*.png")) and (out / "vis" / "accuracy_curves.png").is_file()

    # predict on the raw test images agrees with evaluate (same checkpoint, same preprocessing)
    pred_rows = predict(
        result.best,
        [tiny_dataset / "test" / "000000" / "rgb"],
        tmp_path / "pred.csv",
        vis_dir=tmp_path / "pvis",
        progress=False,
    )
    assert len(pred_rows) == n_test and len(list((tmp_path / "pvis").glob("*.png"))) == n_test
    from cov2pose.data.results import read_results_csv

    evaluated = {(r["scene_id"], r["im_id"]): r for r in read_results_csv(out / "results.csv")}
    for row in read_results_csv(tmp_path / "pred.csv"):
        np.testing.assert_allclose(row["R"], evaluated[(0, row["im_id"])]["R"], atol=1e-5)
        np.testing.assert_allclose(row["t"], evaluated[(0, row["im_id"])]["t"], rtol=1e-5)


def test_existing_run_is_not_overwritten(tiny_cfg):
    cfg = tiny_cfg("trainer.max_epochs=1", "trainer.limit_train_batches=1", "trainer.limit_val_batches=1")
    [result] = train(cfg)
    before = result.best.read_bytes()
    with pytest.raises(FileExistsError, match="trainer.resume=auto"):
        train(cfg)
    assert result.best.read_bytes() == before


def _weights(path):
    state, meta = load_state_dict(path)
    return state, meta


def test_resumed_run_continues_where_it_stopped(tiny_cfg, tmp_path):
    # the paper's path: the backbone trains too, on augmented images; a 1 + 1 epoch run must equal a 2 epoch
    # run (the augmentation of each sample is drawn from the epoch and its index, not from a worker's stream)
    extra = ["trainer.limit_train_batches=3", "data.augment=true", "data.num_workers=1"]
    [full] = train(tiny_cfg(f"trainer.out_dir={tmp_path / 'full'}", "trainer.max_epochs=2", *extra))
    [first] = train(tiny_cfg(f"trainer.out_dir={tmp_path / 'split'}", "trainer.max_epochs=1", *extra))
    [second] = train(
        tiny_cfg(
            f"trainer.out_dir={tmp_path / 'split'}", "trainer.max_epochs=2", "trainer.resume=auto", *extra
        )
    )
    assert first.status == second.status == full.status == "finished"
    state_full, meta_full = _weights(full.last)
    state_split, meta_split = _weights(second.last)
    assert meta_split.epoch == meta_full.epoch == 1
    assert meta_split.global_step == meta_full.global_step > 0
    for key, value in state_full.items():
        torch.testing.assert_close(state_split[key], value, rtol=1e-5, atol=1e-6, msg=key)
    # the resumed run's curves join both of its logged versions: the same validation steps as the full run's
    versions = logged_versions(second.run_dir / "logs" / "csv" / "version_1")
    assert [v.parent.name for v in versions] == ["version_0", "version_1"]
    full_log = full.run_dir / "logs" / "csv" / "version_0" / "metrics.csv"
    expected_steps = [step for step, _ in read_metrics_csv(full_log)["val/loss"]]
    assert [step for step, _ in read_resumed_metrics_csvs(versions)["val/loss"]] == expected_steps
    assert len(expected_steps) == 2


def test_logged_versions_are_the_current_one_and_those_before_it_in_numeric_order(tmp_path):
    for number in (0, 1, 2, 3, 10, 11):
        (tmp_path / f"version_{number}").mkdir()
        if number != 3:  # a version that logged nothing
            (tmp_path / f"version_{number}" / "metrics.csv").write_text("epoch,step\n")
    names = [p.parent.name for p in logged_versions(tmp_path / "version_10")]
    assert names == ["version_0", "version_1", "version_2", "version_10"]


def test_resume_with_another_network_is_refused_and_leaves_the_run_alone(tiny_cfg, tmp_path, capsys):
    out = f"trainer.out_dir={tmp_path / 'run'}"
    [first] = train(tiny_cfg(out, "trainer.max_epochs=1", "trainer.limit_train_batches=1"))
    # without a progress bar each epoch still reports one line
    assert re.search(r"obj_000001 epoch 1/1 \(\d+ s\): train/loss [\d.]+, val/loss", capsys.readouterr().err)
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "run").rglob("*") if p.is_file()}
    changed = tiny_cfg(out, "trainer.max_epochs=2", "trainer.resume=auto", "model.reeig=false")
    with pytest.raises(ValueError, match=r"cannot resume.*model\.reeig: True -> False"):
        train(changed)
    after = {p: p.stat().st_mtime_ns for p in (tmp_path / "run").rglob("*") if p.is_file()}
    assert first.status == "finished" and after == before


class _SendAt(pl.Callback):
    """Stops training mid-epoch the way a user or a scheduler would."""

    def __init__(self, step, how):
        self.step, self.how = step, how

    def on_train_batch_end(self, trainer, *args):
        if trainer.global_step == self.step:
            if self.how == "sigterm":
                os.kill(os.getpid(), signal.SIGTERM)
            else:
                raise KeyboardInterrupt


@pytest.mark.parametrize("how", ["sigterm", "ctrl-c"])
def test_interrupt_leaves_a_resumable_checkpoint(tiny_cfg, how):
    cfg = tiny_cfg("trainer.max_epochs=2", "model.freeze_backbone=true", "data.cache_features=true")
    previous = signal.getsignal(signal.SIGTERM)
    [stopped] = train(cfg, callbacks=[_SendAt(7, how)])
    assert signal.getsignal(signal.SIGTERM) == previous  # Lightning's handler is removed again
    assert stopped.status == "interrupted" and "trainer.resume=auto" in stopped.message
    ckpts = stopped.run_dir / "checkpoints"
    assert torch.load(ckpts / "interrupted.ckpt", weights_only=True)["global_step"] == 7
    steps_per_epoch = -(-read_card(stopped.last).train_size // cfg.trainer.batch_size)
    assert torch.load(ckpts / "last.ckpt", weights_only=True)["global_step"] == steps_per_epoch
    [resumed] = train(apply_overrides(cfg, ["trainer.resume=auto"]))
    assert resumed.status == "finished"
    assert read_card(resumed.last).global_step == 2 * steps_per_epoch


def test_a_run_interrupted_mid_epoch_resumes_to_the_uninterrupted_result(tiny_cfg, tmp_path):
    extra = ["trainer.max_epochs=3", "model.freeze_backbone=true", "data.cache_features=true"]
    [full] = train(tiny_cfg(f"trainer.out_dir={tmp_path / 'full'}", *extra))
    steps_per_epoch = -(-read_card(full.last).train_size // 4)  # batch size 4
    split = tiny_cfg(f"trainer.out_dir={tmp_path / 'split'}", *extra)
    [stopped] = train(split, callbacks=[_SendAt(steps_per_epoch + 2, "sigterm")])  # inside the second epoch
    assert stopped.status == "interrupted"
    clean = torch.load(stopped.run_dir / "checkpoints" / "last.ckpt", weights_only=True)
    assert clean["global_step"] == steps_per_epoch  # the end-of-epoch checkpoint is not overwritten
    [resumed] = train(tiny_cfg(f"trainer.out_dir={tmp_path / 'split'}", *extra, "trainer.resume=auto"))
    assert resumed.status == full.status == "finished"
    state_full, meta_full = _weights(full.last)
    state_resumed, meta_resumed = _weights(resumed.last)
    assert meta_resumed.global_step == meta_full.global_step == 3 * steps_per_epoch
    assert meta_resumed.metrics["val/loss"] == pytest.approx(meta_full.metrics["val/loss"], rel=1e-6)
    for key, value in state_full.items():
        torch.testing.assert_close(state_resumed[key], value, rtol=1e-5, atol=1e-6, msg=key)


class _Poison(pl.Callback):
    """From the second epoch on, NaN weights (a diverged optimizer) or NaN targets (a NaN loss)."""

    def __init__(self, what):
        self.what = what

    def on_train_epoch_start(self, trainer, module):
        if trainer.current_epoch == 1 and self.what == "weights":
            with torch.no_grad():
                for p in module.model.head.parameters():
                    p.fill_(float("nan"))

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        if trainer.current_epoch == 1 and self.what == "loss":
            batch["t"].fill_(float("nan"))


@pytest.mark.parametrize("what", ["weights", "loss"])
def test_nan_stops_the_run_and_keeps_the_last_good_checkpoint(tiny_cfg, what):
    cfg = tiny_cfg("trainer.max_epochs=3", "model.freeze_backbone=true", "data.cache_features=true")
    [result] = train(cfg, callbacks=[_Poison(what)])
    assert result.status == "diverged"
    assert "became nan" in result.message.lower() and "epoch 1" in result.message
    for path in (result.best, result.last):
        state, card = load_state_dict(path)
        assert card.epoch == 0
        assert all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point())
