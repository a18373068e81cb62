"""Lazy public names for packages whose submodules import heavy libraries (torch, trimesh, OpenGL)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence


def lazy_exports(package: str, modules: Mapping[str, Sequence[str]]) -> tuple[Callable, Callable, list[str]]:
    """Module-level ``(__getattr__, __dir__, __all__)`` for ``{submodule: names}``: a name's submodule is
    imported on its first use (the submodule is given relative to ``package``, e.g. ``".bop"``)."""
    where = {name: package + module for module, names in modules.items() for name in names}

    def __getattr__(name: str):
        if name in where:
            return getattr(importlib.import_module(where[name]), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(where)

    return __getattr__, __dir__, sorted(where)
