"""Shared fixtures: a tiny synthetic BOP dataset and a CPU-sized config of the real network."""

from __future__ import annotations

import json

import lightning.pytorch  # noqa: F401  (see below)
import numpy as np
import pytest

# Lightning's log handler writes to the sys.stderr of the moment it is first imported: imported here, that is
# pytest's session-wide capture, not the capsys stream of whichever test happens to import it first (that
# stream is closed after the test, and its "INFO: ..." lines would mix with the stderr that a test reads)

TINY_OVERRIDES = [
    "data.name=synthetic",
    "data.train_splits=[train_pbr]",
    "data.targets_only=false",
    "data.augment=false",
    "data.num_workers=0",
    "data.eval_points=300",
    "model.backbone=efficientnet_lite0",
    "model.pretrained=false",
    "model.input_size=[64,96]",
    "model.head_dtype=float64",
    "model.freeze_backbone=false",
    "trainer.max_epochs=2",
    "trainer.batch_size=4",
    "trainer.accelerator=cpu",
    "trainer.progress_bar=false",
    "trainer.log_every_n_steps=1",
    "optim.lr=1e-3",
]


def _render_small(root, objects: list[str], **counts) -> None:
    """A 128 x 96 synthetic BOP dataset without occluders or depth (the engine tests' data)."""
    from cov2pose.data.synthetic import generate_dataset

    generate_dataset(
        root, objects=objects, width=128, height=96, occluders=0, progress=False, write_depth=False, **counts
    )


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A BOP dataset with one object (the duck): 20 training and 6 test images of 128 x 96."""
    root = tmp_path_factory.mktemp("tiny") / "data"
    _render_small(root, ["duck"], n_train=20, n_test=6)
    return root


@pytest.fixture(scope="session")
def depth_dataset(tmp_path_factory):
    """Duck (no symmetry) and cup (continuous symmetry) in 3 test images of 128 x 96, with depth (the AR's
    and the scorer's tests)."""
    from cov2pose.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("ar") / "data"
    generate_dataset(
        root, objects=["duck", "cup"], width=128, height=96, occluders=1, progress=False, n_train=0,
        n_test=3, preview=False,
    )  # fmt: skip
    return root


@pytest.fixture
def small_synth(tmp_path):
    """Render a small BOP dataset of the named catalogue objects (12 training, 2 test images)."""

    def make(name: str, objects: list[str]):
        root = tmp_path / name
        _render_small(root, objects, n_train=12, n_test=2, preview=False)
        return root

    return make


@pytest.fixture
def tiny_cfg(tiny_dataset, tmp_path):
    from cov2pose.engine.config import load_config

    def make(*overrides: str):
        return load_config(
            None,
            [f"data.root={tiny_dataset}", f"trainer.out_dir={tmp_path / 'run'}", *TINY_OVERRIDES, *overrides],
        )

    return make


@pytest.fixture
def untrained_checkpoint(tiny_cfg, tiny_dataset, tmp_path):
    """A valid checkpoint for object 1 of the tiny dataset, without training (weights at initialisation)."""
    from cov2pose.engine.checkpoint import save_pose_model
    from cov2pose.engine.model_card import ModelCard
    from cov2pose.models import build_model

    cfg = tiny_cfg()
    model = build_model(cfg.model.network())
    scene = tiny_dataset / "test" / "000000"
    K = next(iter(json.loads((scene / "scene_camera.json").read_text()).values()))["cam_K"]
    diameter = json.loads((tiny_dataset / "models" / "models_info.json").read_text())["1"]["diameter"]
    card = ModelCard(
        obj_id=1,
        dataset="synthetic",
        K=np.reshape(K, (3, 3)).tolist(),
        image_size=(96, 128),
        input_size=(64, 96),
        training_config=cfg.to_dict(),
        model_config=model.config.to_dict(),
        normalizer={"t_min": [-100.0, -100.0, 200.0], "t_range": [200.0, 200.0, 400.0]},
        model_info={
            "diameter": diameter,
            "symmetric": False,
            "box": {"min_x": -50, "min_y": -40, "min_z": -30, "size_x": 100, "size_y": 80, "size_z": 60},
        },
    )
    return save_pose_model(tmp_path / "ckpt" / "best.safetensors", model, card)


@pytest.fixture
def tiny_train_argv(tiny_dataset):
    """``cov2pose train`` arguments for the tiny config (one short epoch), writing to ``out_dir``."""

    def make(out_dir, *overrides: str, root=None) -> list[str]:
        quick = ["trainer.max_epochs=1", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1"]
        root = tiny_dataset if root is None else root
        return [
            "train",
            "demo",
            f"data.root={root}",
            f"trainer.out_dir={out_dir}",
            *TINY_OVERRIDES,
            *quick,
            "model.trainable_stages=null",
            "data.cache_features=false",
            *overrides,
        ]

    return make


@pytest.fixture
def command_argv(untrained_checkpoint, tiny_dataset):
    """``cov2pose evaluate`` (on the tiny test split) or ``predict`` (on its images) arguments with the
    untrained checkpoint, writing to ``out``."""

    def make(command: str, out, *extra: str) -> list[str]:
        inputs = (
            ["--data", str(tiny_dataset)]
            if command == "evaluate"
            else [str(tiny_dataset / "test" / "000000" / "rgb")]
        )
        return [command, str(untrained_checkpoint), *inputs, "--out", str(out), *extra]

    return make


@pytest.fixture
def one_line_error(capsys):
    """The stderr of a failed ``cov2pose COMMAND``, checked to be one line without a traceback."""

    def read(command: str) -> str:
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"cov2pose {command}: ") and "\n" not in err and "Traceback" not in err, err
        return err

    return read
