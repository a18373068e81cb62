"""Issue 19 (second probe): checkpoint writes, resume, model-card checks and training setup errors.

Each test's name carries its defect number (``pytest -k defect19``); "also" marks the issue's "Also seen".
"""

from __future__ import annotations

import errno
import json
import logging
import os
import signal
import warnings

import lightning.pytorch as pl
import pytest
import torch

from cov2pose.cli import main
from cov2pose.engine.checkpoint import (
    METADATA_KEY,
    CorruptCheckpointError,
    load_state_dict,
    read_card,
)
from cov2pose.engine.training.run import build_trainer, train


def test_defect19_03_a_failed_checkpoint_write_keeps_the_old_file(tiny_cfg, tmp_path, monkeypatch):
    cfg = tiny_cfg()
    run_dir = tmp_path / "run" / "obj_000001"
    trainer, _ = build_trainer(cfg, run_dir, [])
    writer = trainer.strategy.checkpoint_io  # what Lightning writes every .ckpt with
    path = run_dir / "checkpoints" / "last.ckpt"
    path.parent.mkdir(parents=True)
    writer.save_checkpoint({"state_dict": {"w": torch.zeros(1000)}, "epoch": 1}, path)
    good = path.read_bytes()

    renames = []

    def spy(real):
        def rename(src, dst, *args, **kwargs):
            renames.append((src, dst))
            return real(src, dst, *args, **kwargs)

        return rename

    for name in ("replace", "rename"):
        monkeypatch.setattr(os, name, spy(getattr(os, name)))
    writer.save_checkpoint({"state_dict": {"w": torch.ones(1000)}, "epoch": 2}, path)
    # the new file was written in the checkpoint's own folder (a rename there cannot cross filesystems)
    assert renames and all(os.path.dirname(os.path.abspath(src)) == str(path.parent) for src, _ in renames)
    assert torch.load(path, weights_only=True)["epoch"] == 2
    good = path.read_bytes()

    real_save = torch.save

    def disk_full(obj, file, *args, **kwargs):
        import io

        buffer = io.BytesIO()
        real_save(obj, buffer)
        file.write(buffer.getvalue()[: len(buffer.getvalue()) // 2])  # half of it reaches the disk
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", disk_full)
    with pytest.raises(OSError, match="No space left"):
        writer.save_checkpoint({"state_dict": {"w": torch.full((1000,), 3.0)}, "epoch": 3}, path)
    assert path.read_bytes() == good  # bit for bit
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.ckpt"]  # no temporary file left


class _ValidationCurve(pl.Callback):
    """Sends SIGTERM at one step (a scheduler's stop); the test scripts val/loss per epoch (see below)."""

    def __init__(self, stop_at_step=None):
        self.stop_at_step = stop_at_step

    def on_train_batch_end(self, trainer, *args):
        if trainer.global_step == self.stop_at_step:
            os.kill(os.getpid(), signal.SIGTERM)


def _scripted_validation_loss(monkeypatch, by_epoch):
    """Replace the logged val/loss by ``by_epoch[epoch]``: a validation curve that improves, then worsens."""
    from cov2pose.engine.training.lightning_module import PoseLitModule

    log_parts = PoseLitModule._log_parts

    def scripted(self, stage, parts, batch_size, **options):
        if stage == "val" and not self.trainer.sanity_checking:
            parts = {**parts, "loss": torch.tensor(by_epoch[self.current_epoch])}
        return log_parts(self, stage, parts, batch_size, **options)

    monkeypatch.setattr(PoseLitModule, "_log_parts", scripted)


def test_defect19_05_resume_after_sigterm_exports_the_uninterrupted_best(tiny_cfg, tmp_path, monkeypatch):
    # val/loss 2.0, 3.0, 2.5: the best is epoch 1 (index 0); epoch 2 is no improvement, and the stop comes
    # in epoch 3, so what resumes must be the end of epoch 2 and its export state
    _scripted_validation_loss(monkeypatch, [2.0, 3.0, 2.5])
    steps_per_epoch = 2
    extra = ["trainer.max_epochs=3", "model.freeze_backbone=true", "data.cache_features=true"]
    extra += [f"trainer.limit_train_batches={steps_per_epoch}", "trainer.limit_val_batches=1"]
    extra += [f"data.cache_dir={tmp_path / 'features'}"]  # the runs share the frozen backbone's features
    [full] = train(tiny_cfg(f"trainer.out_dir={tmp_path / 'full'}", *extra))
    split = tiny_cfg(f"trainer.out_dir={tmp_path / 'split'}", *extra)
    [stopped] = train(split, callbacks=[_ValidationCurve(2 * steps_per_epoch + 1)])
    assert stopped.status == "interrupted"
    last = torch.load(stopped.run_dir / "checkpoints" / "last.ckpt", weights_only=True)
    assert last["global_step"] == 2 * steps_per_epoch  # the end of epoch 2, though it did not improve
    # the interrupt message counts epochs as the epoch log does, from 1 (issue 19, "Also seen")
    assert "interrupted in epoch 3/3" in stopped.message and "from the end of epoch 2" in stopped.message
    [resumed] = train(tiny_cfg(f"trainer.out_dir={tmp_path / 'split'}", *extra, "trainer.resume=auto"))
    assert full.status == resumed.status == "finished"
    (state_full, card_full), (state_resumed, card_resumed) = (
        load_state_dict(full.best),
        load_state_dict(resumed.best),
    )
    assert card_full.epoch == card_resumed.epoch == 0
    assert card_resumed.metrics["val/loss"] == card_full.metrics["val/loss"] == 2.0
    for key, value in state_full.items():
        torch.testing.assert_close(state_resumed[key], value, rtol=1e-5, atol=1e-6, msg=key)
    assert load_state_dict(resumed.last)[1].global_step == 3 * steps_per_epoch


def _header(path):
    data = path.read_bytes()
    length = int.from_bytes(data[:8], "little")
    return data, length, json.loads(data[8 : 8 + length])


def test_defect19_06_one_changed_digit_of_the_card_is_refused(untrained_checkpoint):
    from cov2pose.engine.inference.prediction import PosePredictor

    data, length, header = _header(untrained_checkpoint)
    card = header["__metadata__"][METADATA_KEY]
    assert '"t_min": [-100.0, -100.0, 200.0]' in card
    changed = card.replace('"t_min": [-100.0, -100.0, 200.0]', '"t_min": [-100.0, -100.0, 290.0]')
    raw = data[8 : 8 + length].decode()
    new_raw = raw.replace(json.dumps(card)[1:-1], json.dumps(changed)[1:-1])
    assert new_raw != raw and len(new_raw) == len(raw)  # the same length: offsets stay valid
    untrained_checkpoint.write_bytes(data[:8] + new_raw.encode() + data[8 + length :])
    assert read_card(untrained_checkpoint).normalizer["t_min"][2] == 290.0  # it parses; it is just wrong
    with pytest.raises(CorruptCheckpointError, match=r"best.safetensors: the tensors and model card"):
        PosePredictor(untrained_checkpoint)


def test_defect19_13_an_accelerator_cov2pose_does_not_run_on_is_one_line(
    tiny_train_argv, one_line_error, tmp_path
):
    assert main(tiny_train_argv(tmp_path / "run", "trainer.accelerator=tpu")) == 2
    assert "trainer.accelerator=tpu" in one_line_error("train")
    assert not (tmp_path / "run").exists()


def _rewrite_card(path, change):
    """Rewrite the card in a safetensors file's header (its digest then no longer matches: read_card only)."""
    from safetensors.torch import load_file, save_file

    data, _, header = _header(path)
    metadata = header["__metadata__"]
    metadata[METADATA_KEY] = change(metadata[METADATA_KEY])
    save_file(load_file(str(path)), str(path), metadata=metadata)


@pytest.mark.parametrize("key", ["normalizer", "model_config", "input_size"])
@pytest.mark.parametrize("command", ["predict", "evaluate"])
def test_defect19_16_a_card_without_a_field_is_one_line_naming_the_file(
    key, command, untrained_checkpoint, command_argv, one_line_error, tmp_path
):
    def drop(text):
        card = json.loads(text)
        del card[key]
        return json.dumps(card)

    _rewrite_card(untrained_checkpoint, drop)
    assert main(command_argv(command, tmp_path / "out")) == 2
    err = one_line_error(command)
    assert str(untrained_checkpoint) in err and key in err


def test_defect19_also_bad_card_json_names_the_file(
    untrained_checkpoint, command_argv, one_line_error, tmp_path
):
    _rewrite_card(untrained_checkpoint, lambda text: text[:-5])
    assert main(command_argv("predict", tmp_path / "p.csv")) == 2
    err = one_line_error("predict")
    assert str(untrained_checkpoint) in err and "not valid JSON" in err


def test_issue18_a_card_of_an_unknown_version_is_refused_naming_it(untrained_checkpoint):
    _rewrite_card(untrained_checkpoint, lambda text: json.dumps({**json.loads(text), "version": 7}))
    with pytest.raises(ValueError, match=r"best.safetensors: model card version 7; this cov2pose reads"):
        read_card(untrained_checkpoint)


def test_issue18_a_version_1_card_loads_with_its_facts_in_place(untrained_checkpoint):
    from safetensors.torch import load_file, save_file

    card = read_card(untrained_checkpoint)
    v1 = {k: v for k, v in card.to_dict().items() if k not in ("version", "training_config", "symmetries")}
    symmetries = {"axis": [0, 0, 1]}
    v1 |= {"config": card.training_config, "model_info": {**card.model_info, "symmetries": symmetries}}
    v1["legacy_note"] = "a key of an older release"  # read by nothing: left out
    old = untrained_checkpoint.with_name("old.safetensors")
    save_file(load_file(str(untrained_checkpoint)), str(old), metadata={METADATA_KEY: json.dumps(v1)})
    with pytest.warns(UserWarning, match="no SHA-256 digest"):
        _, loaded = load_state_dict(old)
    assert loaded.version == 2 and loaded.symmetries == {"axis": [0, 0, 1]}
    assert loaded.training_config == card.training_config and loaded.model_info == card.model_info
    assert (loaded.obj_id, loaded.input_size, loaded.K) == (card.obj_id, card.input_size, card.K)


def test_defect19_17_resume_from_a_safetensors_model_is_refused_before_any_work(
    untrained_checkpoint, tiny_train_argv, one_line_error, tmp_path
):
    import dataclasses

    from cov2pose.engine.checkpoint import save_pose_model
    from cov2pose.engine.config import load_config
    from cov2pose.models import build_model

    out = tmp_path / "run"
    argv = tiny_train_argv(out, "model.freeze_backbone=true", "data.cache_features=true")
    cfg = load_config(argv[1], argv[2:])
    model = build_model(cfg.model.network())  # a model of this very config: the network check passes
    card = dataclasses.replace(
        read_card(untrained_checkpoint), training_config=cfg.to_dict(), model_config=model.config.to_dict()
    )
    model_file = save_pose_model(tmp_path / "model" / "best.safetensors", model, card)
    assert main([*argv, f"trainer.resume={model_file}"]) == 2
    err = one_line_error("train")
    assert str(model_file) in err and "last.ckpt" in err
    assert not out.exists()  # no run folder, no feature cache


def test_defect19_also_more_cpu_devices_than_cores_is_refused(tiny_train_argv, one_line_error, tmp_path):
    cores = len(os.sched_getaffinity(0))
    argv = tiny_train_argv(tmp_path / "run", f"trainer.devices={cores + 2}", "trainer.strategy=ddp")
    assert main(argv) == 2
    err = one_line_error("train")
    assert f"trainer.devices={cores + 2}" in err and f"{cores} CPU core" in err
    assert not (tmp_path / "run").exists()


class _Records(logging.Handler):
    def __init__(self):
        super().__init__()
        self.messages = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def test_issue18_intended_lightning_notices_are_silent(tiny_cfg, tmp_path):
    records = _Records()
    log = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    log.addHandler(records)
    cfg = tiny_cfg(
        "model.trainable_stages=1",
        "data.cache_features=true",
        "trainer.max_epochs=1",
        "trainer.limit_train_batches=1",
        "trainer.limit_val_batches=1",
    )
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            [result] = train(cfg)
    finally:
        log.removeHandler(records)
    assert result.status == "finished", result.message
    messages = [str(w.message) for w in caught]
    assert not [m for m in messages if "in eval mode" in m], messages
    assert not [m for m in records.messages if "litlogger" in m], records.messages
