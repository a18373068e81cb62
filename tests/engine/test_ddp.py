"""Lightning DDP with 2 CPU processes (gloo), launched the way users launch it: the command line."""

from __future__ import annotations

import os
import subprocess
import sys

from cov2pose.engine.checkpoint import read_card
from cov2pose.engine.config import dump_config


def test_ddp_two_cpu_processes_split_the_data(tiny_cfg, tmp_path):
    cfg = tiny_cfg("trainer.max_epochs=1")
    config = tmp_path / "tiny.yaml"
    config.write_text(dump_config(cfg))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "cov2pose.cli",
            "train",
            str(config),
            "trainer.devices=2",
            "trainer.strategy=ddp",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=400,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    best = tmp_path / "run" / "obj_000001" / "best.safetensors"
    assert best.is_file(), proc.stdout
    card = read_card(best)
    # each of the 2 ranks sees half of the training split per epoch
    per_rank = -(-card.train_size // 2)
    assert card.global_step == -(-per_rank // cfg.trainer.batch_size)
    assert (
        "ddp" in (proc.stdout + proc.stderr).lower() or "distributed" in (proc.stdout + proc.stderr).lower()
    )
