"""mypy finds no error in src/ under pyproject.toml's [tool.mypy] settings (the type check of CI)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(
    importlib.util.find_spec("mypy") is None, reason="mypy is not installed (it is in the dev extra: .[dev])"
)
def test_mypy_finds_no_error_in_src():
    # the cache (.mypy_cache, ignored by git) makes a second run take seconds; a fresh clone takes ~1 minute
    result = subprocess.run(
        [sys.executable, "-m", "mypy", "--no-color-output", "--no-error-summary"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    errors = [line for line in result.stdout.splitlines() if ": error:" in line]
    assert result.returncode == 0 and not errors, result.stdout + result.stderr
