"""`cov2pose demo --quick`: the whole pipeline through the command line, as the README runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from cov2pose.data.synthetic.digest import dataset_digest
from cov2pose.data.synthetic.generator import OWNED_ENTRIES


def test_demo_quick_writes_every_output(tmp_path):
    out = tmp_path / "demo"
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "2"), "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-m", "cov2pose.cli", "demo", "--out", str(out), "--quick", "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for name in ("results.csv", "metrics.json", "report.md"):
        assert (out / name).is_file(), name
    assert (out / "data" / "models" / "models_info.json").is_file()
    assert list((out / "data" / "test").glob("*/rgb/*.png"))
    assert list((out / "run").glob("obj_*/best.safetensors"))
    assert len(list((out / "vis").glob("*.png"))) >= 3
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) >= {"mean", "per_object"}
    assert 0.0 <= metrics["mean"]["add(-s)"] <= 100.0
    for obj_id, scores in metrics["per_object"].items():
        assert obj_id.isdigit() and 0.0 <= scores["add(-s)"] <= 100.0
    digest = dataset_digest(out / "data", OWNED_ENTRIES)  # the rendered files as they are on disk
    assert metrics["dataset_digest"] == digest and digest["sha256"] in (out / "report.md").read_text()
    n_rows = len((out / "results.csv").read_text().strip().splitlines()) - 1
    assert n_rows == sum(s["count"] for s in metrics["per_object"].values())
    assert str(out / "report.md") in proc.stdout and "ADD(-S)" in proc.stdout
    assert 0.0 <= metrics["mean"]["ar"] <= 100.0 and "BOP AR (%)" in proc.stdout
    # --no-progress still logs the long stages: the feature caching and one line per epoch
    assert "caching backbone features of" in proc.stderr and "cached in" in proc.stderr
    assert "obj_000001 epoch 1/" in proc.stderr

    # a folder the demo did not write is refused, and left as it was
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    proc = subprocess.run(
        [sys.executable, "-m", "cov2pose.cli", "demo", "--out", str(foreign), "--quick"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 2 and "not of `cov2pose demo`" in proc.stderr
    assert "nothing was changed" in proc.stderr
    assert (foreign / "notes.txt").read_text() == "keep me"
