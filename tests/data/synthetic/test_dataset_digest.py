"""The rendered dataset's digest (dataset_info.json): stable across renders of a seed, changed by a byte."""

from __future__ import annotations

import json
from pathlib import Path

from cov2pose._files import MARKER
from cov2pose.data.synthetic import generate_dataset
from cov2pose.data.synthetic.digest import dataset_digest
from cov2pose.data.synthetic.generator import OWNED_ENTRIES

TINY = dict(n_train=3, n_test=2, width=64, height=48, images_per_scene=2, progress=False, preview=False)


def recorded_digest(root: Path) -> dict:
    return json.loads((root / "dataset_info.json").read_text())["digest"]


def test_same_seed_renders_give_one_digest_and_another_seed_another(tmp_path):
    a = generate_dataset(tmp_path / "a", seed=3, **TINY)
    b = generate_dataset(tmp_path / "b", seed=3, **TINY)
    c = generate_dataset(tmp_path / "c", seed=4, **TINY)
    assert recorded_digest(a) == recorded_digest(b)
    assert recorded_digest(a)["sha256"] != recorded_digest(c)["sha256"]
    written = [p for p in a.rglob("*") if p.is_file() and p.name not in ("dataset_info.json", MARKER)]
    assert recorded_digest(a)["files"] == len(written)  # every file the generator wrote but its summary
    assert dataset_digest(a, OWNED_ENTRIES) == recorded_digest(a)  # dataset_info.json itself is left out


def test_one_changed_image_byte_changes_the_digest(tmp_path):
    root = generate_dataset(tmp_path / "ds", seed=3, **TINY)
    image = sorted((root / "train_pbr").rglob("*.png"))[-1]
    data = bytearray(image.read_bytes())
    data[len(data) // 2] ^= 0x01
    image.write_bytes(bytes(data))
    assert dataset_digest(root, OWNED_ENTRIES)["sha256"] != recorded_digest(root)["sha256"]
    data[len(data) // 2] ^= 0x01
    image.write_bytes(bytes(data))
    assert dataset_digest(root, OWNED_ENTRIES) == recorded_digest(root)


def test_digest_separates_names_and_contents_and_ignores_creation_order(tmp_path):
    def folder(name: str, files: dict[str, bytes]) -> Path:
        root = tmp_path / name
        for rel, content in files.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_bytes(content)
        return root

    def digest(root: Path) -> str:
        return dataset_digest(root, ("d",))["sha256"]

    base = digest(folder("base", {"d/a": b"xy", "d/b": b""}))
    assert digest(folder("reordered", {"d/b": b"", "d/a": b"xy"})) == base
    assert digest(folder("boundary", {"d/a": b"x", "d/b": b"y"})) != base  # same bytes concatenated
    assert digest(folder("renamed", {"d/a": b"xy", "d/c": b""})) != base
    assert digest(folder("added", {"d/a": b"xy", "d/b": b"", "d/e": b""})) != base
    assert digest(folder("outside", {"d/a": b"xy", "d/b": b"", "other": b"z"})) == base
