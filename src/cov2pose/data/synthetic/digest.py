"""A digest of a rendered dataset's files, so that two machines can tell whether their images differ.

The generator renders deterministically on a machine (the same seed and settings give byte-identical files,
for any number of workers); across machines the scenes and poses are the same, but some bytes may not be
(the benchmark's rendering of 2026-12-19 and one of 2026-12-22 had different digests and the same poses).
A result that differs between two machines with the same digest differs in its training arithmetic, not in
its data.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

INFO_FILE = "dataset_info.json"  # holds the digest, so it is the one file the digest leaves out
_CHUNK = 1 << 20


def dataset_files(root: str | Path, entries: tuple[str, ...]) -> list[Path]:
    """Every file under the top-level ``entries`` of ``root`` (files or folders), except dataset_info.json,
    in a fixed order: sorted by their path relative to ``root`` (POSIX form)."""
    root = Path(root)
    files = []
    for entry in entries:
        path = root / entry
        if path.is_file():
            files.append(path)
        elif path.is_dir():
            files += [p for p in path.rglob("*") if p.is_file()]
    files = [p for p in files if p.relative_to(root).as_posix() != INFO_FILE]
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def dataset_digest(root: str | Path, entries: tuple[str, ...]) -> dict[str, object]:
    """{"sha256": hex digest, "files": count} over :func:`dataset_files`: each file's relative path, its size
    and its bytes, so a renamed, added, removed or changed file changes the digest."""
    root = Path(root)
    files = dataset_files(root, entries)
    digest = hashlib.sha256()
    for path in files:
        name = path.relative_to(root).as_posix().encode("utf-8")
        digest.update(len(name).to_bytes(8, "little") + name + path.stat().st_size.to_bytes(8, "little"))
        with path.open("rb") as f:
            while chunk := f.read(_CHUNK):
                digest.update(chunk)
    return {"sha256": digest.hexdigest(), "files": len(files)}
