"""Shared by every test folder: this folder is on sys.path, so helper modules here (``bop_mutations``) import
by name from any test.

Under pytest-xdist each worker gets its share of the cores, for its own torch and (through OMP_NUM_THREADS)
for the commands its tests run: two workers that each start torch's default of one thread per core put twice
as many spinning OpenMP threads on the machine as it has cores, and CI's `cov2pose demo --quick` then cached
its 1,000 images in 447 s (alone: ~50 s) and ran past its 600 s timeout."""

from __future__ import annotations

import os

import torch


def _threads_per_worker() -> int | None:
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0"))
    if workers <= 1:
        return None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, cores // workers)


_THREADS = _threads_per_worker()
if _THREADS is not None:
    os.environ["OMP_NUM_THREADS"] = str(_THREADS)
    torch.set_num_threads(_THREADS)
