"""cov2pose._malloc: with the tuning, freed large buffers are reused instead of faulted in again."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

PROBE = """
import resource, sys
from cov2pose._malloc import tune_glibc_malloc
applied = tune_glibc_malloc() if sys.argv[1] == "tuned" else False
import numpy as np
faults = []
for _ in range(6):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    buffers = [np.ones(1 << 18, dtype=np.float32) for _ in range(64)]  # 64 x 1 MiB, touched
    del buffers
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(applied, sum(faults[1:]))
"""


def _faults_after_the_first(mode: str, env_extra: dict | None = None) -> tuple[str, int]:
    import os

    env = {**os.environ, **(env_extra or {})}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, env=env, check=True
    )
    applied, faults = out.stdout.split()
    return applied, int(faults)


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt only")
def test_tuned_malloc_reuses_freed_buffers():
    applied, tuned = _faults_after_the_first("tuned")
    _, default = _faults_after_the_first("default")
    assert applied == "True"
    pages = (64 << 20) // 4096
    assert default > 4 * pages  # glibc's default: every round's 64 MiB is faulted in again
    assert tuned < pages  # tuned: the freed heap memory is reused


def test_tuning_can_be_switched_off():
    applied, _ = _faults_after_the_first("tuned", {"COV2POSE_MALLOC_TUNING": "0"})
    assert applied == "False"
