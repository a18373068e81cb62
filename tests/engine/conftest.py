"""Shared fixtures: a tiny synthetic BOP dataset and a CPU-sized config of the real network."""

from __future__ import annotations

import pytest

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


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A BOP dataset with one object (the duck): 20 training and 6 test images of 128 x 96."""
    from cov2pose.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("tiny") / "data"
    generate_dataset(
        root,
        objects=["duck"],
        n_train=20,
        n_test=6,
        width=128,
        height=96,
        occluders=0,
        progress=False,
        write_depth=False,
    )
    return root


@pytest.fixture
def small_synth(tmp_path):
    """Render a small BOP dataset of the named catalogue objects (12 training, 2 test images) under tmp_path."""
    from cov2pose.data.synthetic import generate_dataset

    def make(name: str, objects: list[str]):
        root = tmp_path / name
        generate_dataset(
            root,
            objects=objects,
            n_train=12,
            n_test=2,
            width=128,
            height=96,
            occluders=0,
            progress=False,
            write_depth=False,
            preview=False,
        )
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
