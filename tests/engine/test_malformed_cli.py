"""Property, through the command line: a malformed file in the dataset either leaves the data as it was and
``cov2pose evaluate`` succeeds, or it stops with one line naming the file (exit 2), never a traceback
(issue 11). The mutations are those of the data-level property (``tests/bop_mutations.py``), which reads every
split the way ``train`` does; a train run per example would cost minutes (``train``'s errors through the
command line are tested one by one in test_cli_errors.py and test_write_rule.py)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bop_mutations import KINDS, mutate
from cov2pose.cli import main
from cov2pose.data.base import ImageReadError
from cov2pose.data.bop import BOPFormatError, BOPObjectDataset, load_model_points, load_models_info

EXPECTED_ERRORS = (BOPFormatError, ValueError, FileNotFoundError, ImageReadError)
# few examples (each runs a command), the same ones every run
BASE = settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture], derandomize=True)


def _read(root: Path):
    """What evaluate reads of ``root`` (object 1, test split) as arrays; None if a reader refuses it."""
    try:
        ds = BOPObjectDataset(root, "test", 1)
        samples = [ds[i] for i in range(len(ds))]
        info, points = load_models_info(root)[1], load_model_points(root, 1)
    except EXPECTED_ERRORS:
        return None
    poses = [
        np.concatenate([s["image"].ravel() / 255.0, s["R"].ravel(), s["t"].ravel(), s["K"].ravel()])
        for s in samples
    ]
    return info, points, np.stack(poses)


def _same(a, b) -> bool:
    return a is not None and a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


@settings(BASE, max_examples=8)
@given(kind=st.sampled_from(KINDS), data=st.data())
def test_evaluate_on_a_malformed_dataset(untrained_checkpoint, tiny_dataset, capsys, kind, data):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        shutil.copytree(tiny_dataset, root)
        mutated = mutate(root, kind, data)
        argv = ["evaluate", str(untrained_checkpoint), "--data", str(root), "--out", f"{tmp}/eval"]
        code = main([*argv, "--num-vis", "0"])
        err = capsys.readouterr().err.strip().splitlines()
        if _same(_read(root), _read(tiny_dataset)):
            assert code == 0, (mutated, err)  # what evaluate reads is intact
            return
        assert code == 2 and len(err) == 1 and "Traceback" not in err[0], (mutated, code, err)
        assert not Path(f"{tmp}/eval").exists(), "a failed evaluate leaves no output behind"
        assert str(mutated) in err[0] or str(mutated.with_suffix("")) in err[0], (mutated, err)
