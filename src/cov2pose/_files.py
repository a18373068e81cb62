"""Writing files without losing any: atomic writes, and the one rule for every command that writes.

Atomic writes: write a temporary sibling, then rename it; ``os.replace`` within one folder is atomic, so an
interrupted or failed write leaves the previous file intact.

The write rule (README, "Using it"): nothing a command did not write is deleted or overwritten. A command
writes into a new or empty folder, or into a folder that carries its own marker (``.cov2pose.json`` naming the
command that wrote it), and there replaces only the entries it owns. A non-empty folder without such a
marker is refused before anything is written, with a one-line error saying that nothing was changed. A
single output file (``predict --out results.csv``) must not be one of the command's inputs, and an existing
one is replaced only when the user asked for it (``--overwrite``).
"""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; it replaces ``path`` when the block ends without error.

    On an exception the temporary file is removed and ``path`` stays as it was. Creates the parent folder.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # unique per process and call, so that two writers of one path never share a temporary file
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8, ``\\n`` line ends) to ``path`` through :func:`atomic_path`; returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8", newline="\n")
    return Path(path)


# ---------------------------------------------------------------- the write rule
MARKER = ".cov2pose.json"


def marker_command(folder: str | os.PathLike) -> str | None:
    """The command named by ``folder``'s marker, or None (no marker, or one that cannot be read)."""
    try:
        content = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    command = content.get("command") if isinstance(content, dict) else None
    return command if isinstance(command, str) else None


def check_output_dir(
    path: str | os.PathLike,
    command: str,
    *,
    accept: Iterable[str] = (),
    legacy: Callable[[Path], bool] | None = None,
    what: str = "--out",
    overwrite_option: str | None = None,
) -> bool:
    """Raise unless ``cov2pose COMMAND`` may write into ``path``; nothing is written. True if it holds output.

    ``accept``: other commands whose folders this one may write into (``evaluate`` into a ``demo`` folder).
    ``legacy``: recognises a folder the command wrote before markers existed. ``what``: how the user named the
    path (``--out``, ``trainer.out_dir``), for the message. ``overwrite_option``: if given, a folder holding
    earlier output is refused too unless that option was passed (the caller checks it and passes None).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"{what} {path}: exists and is not a folder (nothing was changed)")
    if not path.is_dir() or not any(path.iterdir()):
        return False
    owner = marker_command(path)
    if owner in (command, *accept) or (owner is None and legacy is not None and legacy(path)):
        if overwrite_option is not None:
            raise FileExistsError(
                f"{what} {path}: folder is not empty: it holds earlier output of "
                f"`cov2pose {owner or command}`; pass {overwrite_option} to replace it (nothing was changed)"
            )
        return True
    held = f"holds the output of `cov2pose {owner}`" if owner else f"has no {MARKER} marker of cov2pose"
    raise FileExistsError(
        f"{what} {path}: folder is not empty and {held}, not of `cov2pose {command}`; choose a new or empty "
        "folder (nothing was changed)"
    )


def claim_output_dir(
    path: str | os.PathLike,
    command: str,
    owned: Sequence[str] = (),
    *,
    accept: Iterable[str] = (),
    legacy: Callable[[Path], bool] | None = None,
    what: str = "--out",
) -> Path:
    """Check ``path`` (:func:`check_output_dir`), create it, mark it and remove the ``owned`` entries in it.

    ``owned``: names (or glob patterns) of the entries the command writes afresh, removed first so that no
    stale output of an earlier run survives next to the new one. Nothing else in the folder is touched. A
    folder marked by an accepted other command keeps its marker.
    """
    path = Path(path)
    check_output_dir(path, command, accept=accept, legacy=legacy, what=what)
    path.mkdir(parents=True, exist_ok=True)
    if marker_command(path) not in (command, *accept):
        text = json.dumps(
            {"command": command, "written_by": "cov2pose", "note": _NOTE.format(command)}, indent=2
        )
        write_text_atomic(path / MARKER, text + "\n")
    for entry in path.iterdir():
        if entry.name != MARKER and any(fnmatch.fnmatchcase(entry.name, pattern) for pattern in owned):
            _remove(entry)
    return path


@contextmanager
def writing_into(
    path: str | os.PathLike, command: str, owned: Sequence[str] = (), **options
) -> Iterator[Path]:
    """:func:`claim_output_dir` for the span of a command: if the command fails there, a folder that was new
    or empty before is left as it was (removed, or emptied again), so a failed run leaves no partial output
    that looks like a result."""
    path = Path(path)
    existed = path.is_dir()
    fresh = not existed or not any(path.iterdir())
    claimed = claim_output_dir(path, command, owned, **options)
    try:
        yield claimed
    except BaseException:
        if fresh and not existed:
            shutil.rmtree(path, ignore_errors=True)
        elif fresh:
            for entry in path.iterdir():
                _remove(entry)
        raise


def _remove(entry: Path) -> None:
    """Delete a file, a link (not what it points to) or a folder tree."""
    shutil.rmtree(entry) if entry.is_dir() and not entry.is_symlink() else entry.unlink()


_NOTE = "written by `cov2pose {0}`; `cov2pose {0}` may replace what it wrote here, and nothing else"


def check_output_file(
    path: str | os.PathLike,
    inputs: Iterable[str | os.PathLike] = (),
    *,
    overwrite: bool = False,
    input_suffixes: Iterable[str] = (),
    what: str = "--out",
) -> Path:
    """Refuse an output file that is an input, a folder, or an existing file without ``overwrite``.

    ``inputs``: the command's input files and folders; ``path`` counts as an input if it is one of the files,
    or lies in one of the folders with one of ``input_suffixes`` (a file the command would read there).
    Nothing is written.
    """
    path = Path(path)
    resolved = path.resolve()
    suffixes = {s.lower() for s in input_suffixes}
    for item in inputs:
        item = Path(item).resolve()
        if resolved == item or (
            item.is_dir() and resolved.parent == item and path.suffix.lower() in suffixes
        ):
            raise FileExistsError(
                f"{what} {path}: is one of the inputs ({item}); choose another output file "
                "(nothing was changed)"
            )
    if path.is_dir():
        raise FileExistsError(f"{what} {path}: is a folder; expected a file name (nothing was changed)")
    if path.exists() and not overwrite:
        raise FileExistsError(
            f"{what} {path}: file exists; pass --overwrite to replace it, or choose another name "
            "(nothing was changed)"
        )
    return path
