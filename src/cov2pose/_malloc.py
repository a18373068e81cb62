"""glibc malloc tuning for PyTorch on the CPU: keep freed activation buffers instead of returning them.

By default glibc serves allocations above ~128 KiB with ``mmap`` and gives freed memory back to the kernel
(``munmap`` / trimming the heap top), so every batch of a CNN faults its multi-megabyte activation
buffers in again: on a 2-core machine ~8,700 minor page faults per image and a third of the frozen
backbone's time in the kernel (issue 8). Serving every allocation from the heap and never trimming it
removes the faults; memory stays at its peak, which the next batch reuses anyway.
"""

from __future__ import annotations

import ctypes
import os
import platform

# mallopt parameters of glibc's malloc.h
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_MAX, _M_ARENA_MAX = -1, -2, -4, -8
_INT_MAX = (1 << 31) - 1  # mallopt takes a C int
DISABLE_VARIABLE = "COV2POSE_MALLOC_TUNING"  # "0": leave glibc's defaults


def tune_glibc_malloc() -> bool:
    """Set glibc's malloc to keep freed memory (no mmap'd chunks, no trimming, one arena); True if applied.

    A no-op (False) on other C libraries, or with ``COV2POSE_MALLOC_TUNING=0`` in the environment. It acts
    on allocations made after the call, so call it early (``cov2pose`` does, before importing torch).
    """
    if os.environ.get(DISABLE_VARIABLE, "1") == "0" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    settings = ((_M_MMAP_MAX, 0), (_M_TRIM_THRESHOLD, _INT_MAX), (_M_TOP_PAD, 1 << 30), (_M_ARENA_MAX, 1))
    return all(libc.mallopt(parameter, value) == 1 for parameter, value in settings)
