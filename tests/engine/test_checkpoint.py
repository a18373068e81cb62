from __future__ import annotations

import json
import pathlib
import pickle

import pytest
import torch

from cov2pose.engine.checkpoint import (
    UnsafeCheckpointError,
    load_state_dict,
    read_card,
    resolve_checkpoint,
    safe_torch_load,
    save_pose_model,
)


class _CreatesFile:
    """Unpickling this object would create a file: the code a malicious checkpoint could run."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.path),))


def _card(**changes):
    from cov2pose.engine.model_card import ModelCard

    fields = {
        "obj_id": 5,
        "K": ((500.0, 0.0, 320.0), (0.0, 500.0, 240.0), (0.0, 0.0, 1.0)),
        "input_size": (64, 96),
        "model_config": {"backbone": "efficientnet_lite0"},
        "normalizer": {"t_min": [0.0, 0.0, 0.0], "t_range": [1.0, 1.0, 1.0]},
        "model_info": {"diameter": 100.0},
    }
    return ModelCard(**{**fields, **changes})


def _meta():
    """A card as the JSON of a checkpoint holds it."""
    return _card().to_dict()


def test_safetensors_round_trip_with_metadata(tmp_path):
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Linear(4, 2))
    path = save_pose_model(tmp_path / "best.safetensors", net, _card())
    state, card = load_state_dict(path)
    for key, value in net.state_dict().items():
        assert torch.equal(state[key], value)
    assert card == _card()  # every field survives the round trip
    assert json.loads((tmp_path / "best.json").read_text())["input_size"] == [64, 96]
    assert resolve_checkpoint(tmp_path) == path  # a run directory resolves to its best model
    assert not list(tmp_path.glob("*.tmp"))


def test_pickled_code_is_refused_and_never_run(tmp_path):
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "cov2pose": {"format": "cov2pose-model"}, "x": _CreatesFile(marker)}, evil)
    with pytest.raises(UnsafeCheckpointError, match=r"evil.ckpt: refused to load: the file contains pickled"):
        safe_torch_load(evil)
    with pytest.raises(UnsafeCheckpointError):
        load_state_dict(evil)
    assert not marker.exists()


def test_plain_pickle_file_is_refused(tmp_path):
    marker = tmp_path / "pwned"
    evil = tmp_path / "model.pth"
    evil.write_bytes(pickle.dumps({"weights": _CreatesFile(marker)}))
    with pytest.raises(UnsafeCheckpointError, match="model.pth"):
        safe_torch_load(evil)
    assert not marker.exists()


def test_tensor_only_torch_checkpoint_loads(tmp_path):
    path = tmp_path / "ok.ckpt"
    old = {k: v for k, v in _meta().items() if k != "version"}  # card version 1: no version key
    torch.save({"state_dict": {"model.w": torch.ones(2)}, "cov2pose": old}, path)
    with pytest.warns(UserWarning, match="no SHA-256 digest"):  # written without cov2pose's digest
        state, card = load_state_dict(path)
    assert torch.equal(state["w"], torch.ones(2)) and card.obj_id == 5


def test_broken_files_give_clear_errors(tmp_path):
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match="bad.safetensors: not a readable safetensors"):
        read_card(bad)
    with pytest.raises(FileNotFoundError, match="missing.safetensors"):
        read_card(tmp_path / "missing.safetensors")
    with pytest.raises(FileNotFoundError, match="without best.safetensors"):
        resolve_checkpoint(tmp_path)
    from safetensors.torch import save_file

    save_file({"w": torch.ones(1)}, str(tmp_path / "foreign.safetensors"))
    with pytest.raises(ValueError, match="without cov2pose metadata"):
        read_card(tmp_path / "foreign.safetensors")


def test_best_export_follows_model_checkpoints_best_score_and_survives_resume(tmp_path):
    from types import SimpleNamespace

    from cov2pose.engine.training.run import SafeExport

    net = torch.nn.Linear(2, 2)
    module = SimpleNamespace(model=net, model_card=lambda: _card(epoch=epoch))
    checkpoints = SimpleNamespace(best_model_score=None)
    export = SafeExport(tmp_path, checkpoints)

    def validate(loss, best):
        checkpoints.best_model_score = None if best is None else torch.tensor(best)
        trainer = SimpleNamespace(callback_metrics={"val/loss": torch.tensor(loss)}, is_global_zero=True)
        export.export(trainer, module)
        return read_card(tmp_path / "best.safetensors").epoch, read_card(tmp_path / "last.safetensors")

    epoch = 0
    assert validate(2.0, 2.0)[0] == 0
    epoch = 1
    assert validate(1.0, 1.0)[0] == 1  # a new best
    epoch = 2
    assert validate(1.0, 1.0)[0] == 1  # a tie is no new best: ModelCheckpoint kept epoch 1
    epoch = 3
    best, last = validate(float("nan"), 1.0)
    assert best == 1 and last.epoch == 2  # a non-finite validation exports nothing
    resumed = SafeExport(tmp_path, checkpoints)
    resumed.load_state_dict(export.state_dict())
    export = resumed
    epoch = 4
    assert validate(1.5, 1.0)[0] == 1  # after resuming, a worse epoch is not exported as best
    legacy = SafeExport(tmp_path, checkpoints)
    legacy.load_state_dict({"best_loss": 1.0})  # the state 0.1.0 wrote
    assert legacy.exported_best == 1.0


def _flip_a_weight_byte(path, tensor_name):
    """Flip one byte inside the data of ``tensor_name`` (safetensors: 8-byte length, JSON header, data)."""
    data = bytearray(path.read_bytes())
    header_len = int.from_bytes(data[:8], "little")
    begin, _ = json.loads(data[8 : 8 + header_len])[tensor_name]["data_offsets"]
    data[8 + header_len + begin + 1] ^= 0x10
    path.write_bytes(bytes(data))


def test_a_flipped_byte_in_the_weights_is_refused(tmp_path):
    from cov2pose.engine.checkpoint import CorruptCheckpointError

    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Linear(4, 2))
    path = save_pose_model(tmp_path / "best.safetensors", net, _card())
    _flip_a_weight_byte(path, "1.weight")
    read_card(path)  # the metadata is intact
    with pytest.raises(
        CorruptCheckpointError, match=r"best.safetensors: the tensors and model card do not match the SHA"
    ):
        load_state_dict(path)


def test_a_checkpoint_written_before_digests_loads_with_one_warning(tmp_path):
    from safetensors.torch import save_file

    from cov2pose.engine.checkpoint import METADATA_KEY
    from cov2pose.engine.model_card import FORMAT

    weights = {"w": torch.arange(6.0).reshape(2, 3)}
    path = tmp_path / "old.safetensors"
    old = {k: v for k, v in _meta().items() if k != "version"}  # card version 1
    save_file(weights, str(path), metadata={METADATA_KEY: json.dumps({**old, "format": FORMAT})})
    with pytest.warns(UserWarning, match="old.safetensors: no SHA-256 digest") as record:
        state, _ = load_state_dict(path)
        load_state_dict(path)  # once per file
    assert len(record) == 1 and torch.equal(state["w"], weights["w"])


def test_a_flipped_byte_in_a_lightning_checkpoint_is_refused(tmp_path):
    from cov2pose.engine.checkpoint import (
        DIGEST_KEY,
        CorruptCheckpointError,
        lightning_checkpoint_digest,
    )

    ckpt = {
        "state_dict": {"model.w": torch.arange(300, dtype=torch.float32)},
        "optimizer_states": [{"state": {0: {"exp_avg": torch.ones(300)}}, "param_groups": []}],
        "cov2pose": _meta(),
    }
    ckpt[DIGEST_KEY] = lightning_checkpoint_digest(ckpt)
    good, bad = tmp_path / "good.ckpt", tmp_path / "bad.ckpt"
    torch.save(ckpt, good)
    assert torch.equal(load_state_dict(good)[0]["w"], ckpt["state_dict"]["model.w"])
    data = bytearray(good.read_bytes())
    raw = ckpt["optimizer_states"][0]["state"][0]["exp_avg"].numpy().tobytes()
    at = data.find(raw)  # torch stores tensor bytes uncompressed in its zip archive
    data[at + 5] ^= 0x01
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptCheckpointError, match="bad.ckpt: the tensors and model card do not match"):
        load_state_dict(bad)
