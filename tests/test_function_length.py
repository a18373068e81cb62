"""Every function in src/ fits on a screen: at most 60 lines from its ``def`` to its last line."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "cov2pose"
MAX_LINES = 60


def long_functions(src: Path, limit: int = MAX_LINES) -> list[str]:
    found = []
    for path in sorted(src.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > limit:
                    found.append(f"{path.relative_to(src)}:{node.lineno} {node.name}: {lines} lines")
    return found


def test_no_function_is_longer_than_60_lines():
    assert long_functions(SRC) == []


def test_the_check_counts_from_def_to_the_last_line(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(60))
    (tmp_path / "m.py").write_text(f"def short():\n    pass\n\n\ndef long():\n{body}\n")
    assert long_functions(tmp_path) == ["m.py:5 long: 61 lines"]
