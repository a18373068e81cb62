"""Property: a malformed BOP dataset either loads exactly as the valid one, or stops with one line naming the
file (issue 11). Mutations of one file of a valid tiny dataset: missing, empty, truncated, a value of the
wrong type, non-finite, of the wrong shape, an invalid rotation, an object behind the camera, an invalid
camera, an image of another size. Never a traceback of another kind, never a silently different result.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bop_mutations import KINDS, mutate
from cov2pose.data.base import ImageReadError
from cov2pose.data.bop import (
    BOPFormatError,
    BOPObjectDataset,
    load_model_points,
    load_models_info,
    load_test_targets,
)

# the errors a reader may stop with; each must name the file
EXPECTED_ERRORS = (BOPFormatError, ValueError, FileNotFoundError, ImageReadError)
READS = [
    (split, obj, targets)
    for split in ("test", "train_pbr")
    for obj in (1, 2)
    for targets in (False, True)
    if not (targets and split != "test")
]


def load_everything(root: Path) -> dict:
    """What the engine reads of a BOP dataset: models, targets, every sample of every object and split."""
    found: dict = {"models_info": load_models_info(root), "targets": load_test_targets(root)}
    for obj in (1, 2):
        found[f"points {obj}"] = load_model_points(root, obj)
    for split, obj, targets in READS:
        ds = BOPObjectDataset(root, split, obj, targets_only=targets)
        samples = [ds[i] for i in range(len(ds))]
        found[(split, obj, targets)] = [
            {**s, "image_path": Path(s["image_path"]).relative_to(root)} for s in samples
        ]
    return found


def assert_same(a, b, where="") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), where
        for key in a:
            assert_same(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}/{i}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.shape == b.shape and np.array_equal(a, b), where
    else:
        assert a == b, where


class Valid:
    """The valid tiny dataset and its load (with a short repr: hypothesis prints its arguments)."""

    def __init__(self, root: Path, found: dict):
        self.root, self.found = root, found

    def __repr__(self) -> str:
        return "<the valid tiny dataset>"


@pytest.fixture(scope="module")
def valid(tiny_bop_template):
    root, truth = tiny_bop_template
    found = load_everything(root)
    # anchor: the reference load is the writer's own record (tested in full in test_bop_reader.py)
    first = found[("test", 1, False)][0]
    record = next(
        i for i in truth["instances"] if i["path"] == root / first["image_path"] and i["obj_id"] == 1
    )
    np.testing.assert_allclose(first["R"], record["R"], atol=1e-6)
    np.testing.assert_array_equal(first["image"], record["image"])
    return Valid(root, found)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(KINDS), data=st.data())
def test_a_malformed_file_loads_exactly_or_stops_naming_it(valid, kind, data):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "tiny"
        shutil.copytree(valid.root, root)
        mutated = mutate(root, kind, data)
        try:
            found = load_everything(root)
        except EXPECTED_ERRORS as exc:
            message = str(exc)
            assert "\n" not in message, message
            # a missing image is named by its stem (the reader accepts .png, .jpg and .jpeg)
            assert str(mutated) in message or str(mutated.with_suffix("")) in message, (
                kind,
                mutated,
                message,
            )
            return
        for key, value in valid.found.items():
            if isinstance(key, tuple):  # a missing or unreadable mask is optional: the sample has mask None
                value = [
                    dict(s, mask=None) if m["mask"] is None else s
                    for s, m in zip(value, found[key], strict=False)
                ]
            assert_same(value, found[key], f"{kind} {mutated.relative_to(root)}: {key}")
