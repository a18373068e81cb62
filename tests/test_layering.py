"""The import graph of cov2pose has no back arrows.

    cli -> engine -> {models, data, metrics, viz, analysis} -> pose -> spd;   render beside spd

A package imports only packages on its own level or below, packages on one level never import each other in
a cycle, ``spd`` imports nothing of ours and ``pose`` only ``spd``. The modules at the package root
(``cov2pose/_files.py``, ...) are dependency-free helpers below every package but ``spd``. Every import
counts, including the ones inside functions.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "cov2pose"
ROOT = "<root>"  # the modules directly under cov2pose/
LEVELS = {
    ROOT: 0,
    "spd": 1,
    "render": 1,
    "pose": 2,
    "models": 3,
    "data": 3,
    "metrics": 3,
    "viz": 3,
    "analysis": 3,
    "engine": 4,
    "cli": 5,
}
ONLY = {"spd": set(), "pose": {"spd", ROOT}, ROOT: {ROOT}}


def _module_name(path: Path, src: Path) -> str:
    parts = list(path.relative_to(src.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _package(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1:
        return ROOT
    return (
        ROOT
        if parts[1] in ("__init__", "_files", "_lazy", "_malloc", "_typed_config", "errors")
        else parts[1]
    )


def imported_modules(path: Path, src: Path) -> list[tuple[int, str]]:
    """(line, module) of every ``cov2pose`` import in a file, relative imports resolved."""
    module = _module_name(path, src)
    here = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                names = [".".join(base + ([node.module] if node.module else []))]
            else:
                names = [node.module or ""]
        else:
            continue
        found += [(node.lineno, name) for name in names if name.split(".")[0] == "cov2pose"]
    return found


def violations(src: Path) -> list[str]:
    """Every import that goes up a level, breaks a package's own rule, or closes a cycle of packages."""
    problems, edges = [], {}
    for path in sorted(src.rglob("*.py")):
        source = _package(_module_name(path, src))
        for line, name in imported_modules(path, src):
            target = _package(name)
            if target == source:
                continue
            where = f"{path.relative_to(src.parent)}:{line} imports {name}"
            if target not in LEVELS or source not in LEVELS:
                problems.append(f"{where}: package not placed in the layering (add it to LEVELS)")
            elif target not in ONLY.get(source, {target}) or LEVELS[target] > LEVELS[source]:
                problems.append(f"{where}: {source} may not import {target}")
            edges.setdefault(source, {}).setdefault(target, where)
    problems += _cycles(edges)
    return problems


def _cycles(edges: dict[str, dict[str, str]]) -> list[str]:
    """One message per package import cycle, naming an import on it."""
    found, state = [], {}

    def visit(package: str, trail: list[str]) -> None:
        state[package] = "open"
        for target, where in edges.get(package, {}).items():
            if state.get(target) == "open":
                cycle = (
                    trail[trail.index(target) :] + [package, target] if target in trail else [package, target]
                )
                found.append(f"cycle {' -> '.join(cycle)} (e.g. {where})")
            elif target not in state:
                visit(target, [*trail, package])
        state[package] = "done"

    for package in sorted(edges):
        if package not in state:
            visit(package, [])
    return found


def test_no_package_imports_upward_or_in_a_cycle():
    assert violations(SRC) == []


def _write(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / "cov2pose" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "cov2pose"


@pytest.mark.parametrize(
    "files, expected",
    [
        ({"spd/a.py": "import cov2pose.pose.rotation\n"}, "spd may not import pose"),
        (
            {"pose/a.py": "def f():\n    from cov2pose.models import build_model\n"},
            "pose may not import models",
        ),
        ({"models/a.py": "from ..engine import config\n"}, "models may not import engine"),
        ({"spd/a.py": "from cov2pose import _files\n"}, "spd may not import <root>"),
        ({"newpkg/a.py": "import cov2pose.spd\n"}, "not placed in the layering"),
        (
            {
                "data/a.py": "from cov2pose.metrics import add\n",
                "metrics/b.py": "from cov2pose.data import bop\n",
            },
            "cycle",
        ),
    ],
)
def test_the_check_catches_what_it_should(tmp_path, files, expected):
    problems = violations(_write(tmp_path, files))
    assert any(expected in p for p in problems), problems


def test_the_check_accepts_downward_and_sideways_imports(tmp_path):
    files = {
        "pose/a.py": "from cov2pose.spd import reeig\nfrom cov2pose._files import atomic_path\n",
        "metrics/b.py": "from cov2pose.data.bop_objects import object_name\nfrom cov2pose.pose import a\n",
        "engine/c.py": "from . import d\nfrom cov2pose.metrics import b\n",
    }
    assert violations(_write(tmp_path, files)) == []
