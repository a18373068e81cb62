"""Writing files without losing any: the atomic writer and the one write rule (docs/FILES.md).

Atomic writes: write a temporary sibling, then rename it; ``os.replace`` within one folder is atomic, so an
interrupted or failed write leaves the previous file intact.

The rule, enforced here: :func:`check_output_dir` refuses a non-empty folder without the command's marker
(``.cov2pose.json``) before anything is written; :func:`writing_into` stages a run's output and swaps it in
over the files the marker's manifest says the command wrote last time, only when the run succeeds;
:func:`check_output_file` refuses an output file that is an input.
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
from typing import TYPE_CHECKING, TypedDict

if TYPE_CHECKING:
    from typing_extensions import Unpack  # typing's own from Python 3.11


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


class OutputDirRule(TypedDict, total=False):
    """How a command recognises its output folder: the keywords of :func:`claim_output_dir`."""

    accept: Iterable[str]
    legacy: Callable[[Path], bool] | None
    what: str


class OutputDirCheck(OutputDirRule, total=False):
    """The keywords of :func:`check_output_dir` and :func:`writing_into`: the rule and how to overwrite."""

    overwrite_option: str | None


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
    if owner == command and not holds_output(path):  # a killed first run: nothing to keep
        return False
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
    """Check ``path`` (:func:`check_output_dir`), create it and mark it; remove the ``owned`` entries in it.

    For commands that write in place (train, ablate: a resumable run keeps what it finished); the others
    write through :func:`writing_into`. ``owned``: names (or glob patterns) of the entries the command
    writes afresh, removed first so that no stale output of an earlier run survives next to the new one.
    Nothing else in the folder is touched. A folder marked by an accepted other command keeps its marker.
    """
    path = Path(path)
    check_output_dir(path, command, accept=accept, legacy=legacy, what=what)
    path.mkdir(parents=True, exist_ok=True)
    _mark(path, command, accept)
    for entry in path.iterdir():
        if entry.name != MARKER and any(fnmatch.fnmatchcase(entry.name, pattern) for pattern in owned):
            _remove(entry)
    return path


STAGING = ".cov2pose-staging-"  # a run's output before it is swapped in; a leftover is a killed run's
BACKUP = ".cov2pose-backup-"  # the previous output while the new one is swapped in


@contextmanager
def writing_into(
    path: str | os.PathLike, command: str, owned: Sequence[str] = (), **options: Unpack[OutputDirCheck]
) -> Iterator[Path]:
    """The write rule for the span of a command: yields a staging folder inside ``path`` to write to.

    ``path`` is checked (:func:`check_output_dir` with ``options``) and marked. When the block ends without
    error the staged files replace the files the command wrote there last time (the manifest ``files`` of
    the marker; a folder of before manifests: its ``owned`` entries), and the manifest becomes the new
    files. When it fails, the staging folder goes and the previous output stays as it was (a folder that
    was new is removed again). Leftover staging folders of a killed run are removed first.
    """
    path = Path(path)
    check_output_dir(path, command, **options)
    existed = path.is_dir()
    fresh = not existed or not holds_output(path)
    path.mkdir(parents=True, exist_ok=True)
    accept = tuple(options.get("accept", ()))
    _mark(path, command, accept)
    for leftover in path.glob(f"{STAGING}*"):
        _remove(leftover)
    staging = path / f"{STAGING}{uuid.uuid4().hex[:8]}"
    staging.mkdir()
    try:
        yield staging
        _swap_in(path, staging, command, owned, accept)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        if fresh and not existed:
            shutil.rmtree(path, ignore_errors=True)
        elif fresh:
            (path / MARKER).unlink(missing_ok=True)
        raise
    shutil.rmtree(staging, ignore_errors=True)


def manifest(folder: str | os.PathLike, command: str) -> list[str] | None:
    """The files (relative, ``/``-separated) ``command`` last wrote into ``folder``; None if not recorded."""
    files = _marker(Path(folder)).get("files", {}).get(command)
    return [str(f) for f in files] if isinstance(files, list) else None


def _marker(folder: Path) -> dict:
    try:
        content = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return content if isinstance(content, dict) else {}


def _mark(path: Path, command: str, accept: Iterable[str], files: dict | None = None) -> None:
    """Write the marker of ``command`` (an accepted command's marker stays) with the manifests ``files``."""
    content = _marker(path)
    current = content.get("command")
    if current in (command, *accept):
        owner, manifests = current, dict(content.get("files") or {})
    else:
        owner, manifests = command, {}
    if current == owner and files is None:
        return
    manifests.update(files or {})
    text = {"command": owner, "written_by": "cov2pose", "note": _NOTE.format(owner), "files": manifests}
    write_text_atomic(path / MARKER, json.dumps(text, indent=2) + "\n")


def _files_below(folder: Path) -> list[str]:
    """Every file (and link) below ``folder``, relative, ``/``-separated."""
    files = (p for p in folder.rglob("*") if p.is_symlink() or not p.is_dir())
    return sorted(p.relative_to(folder).as_posix() for p in files)


def holds_output(folder: Path) -> bool:
    """Anything in ``folder`` but the marker and the leftovers of a killed run (staging folders)."""
    return any(e.name != MARKER and not e.name.startswith(STAGING) for e in folder.iterdir())


def _swap_in(path: Path, staging: Path, command: str, owned: Sequence[str], accept: tuple) -> None:
    """Move the staged files into ``path`` over the command's previous ones (kept in a backup until the new
    ones are in place: a failure restores them); record the new manifest."""
    new = _files_below(staging)
    old = manifest(path, command)
    if old is None:  # a folder written before manifests: its owned entries, as they were then replaced
        old = [e.name for e in path.iterdir() if any(fnmatch.fnmatchcase(e.name, p) for p in owned)]
    else:
        foreign = [rel for rel in new if rel not in set(old) and _exists(path / rel)]
        if foreign:
            raise FileExistsError(
                f"{path / foreign[0]}: exists and was not written by `cov2pose {command}`; move it away and "
                "run again (nothing was changed)"
            )
    backup = path / f"{BACKUP}{uuid.uuid4().hex[:8]}"
    backed: list[str] = []
    moved: list[str] = []
    try:
        for rel in sorted({*old, *new} - {MARKER}):
            if _exists(path / rel):  # not when a folder above it went already
                _move(path / rel, backup / rel)
                backed.append(rel)
        # in the order they were written: a file written last to mark a complete output comes in last
        for rel in sorted(new, key=lambda rel: (staging / rel).lstat().st_mtime_ns):
            _move(staging / rel, path / rel)
            moved.append(rel)
        for folder in staging.rglob("*"):  # empty folders the command made (evaluate's vis/ without pictures)
            if folder.is_dir():
                (path / folder.relative_to(staging)).mkdir(parents=True, exist_ok=True)
        _mark(path, command, accept, {command: new})
    except BaseException:
        for rel in moved:
            (path / rel).unlink(missing_ok=True)
        for rel in backed:
            _move(backup / rel, path / rel)
        raise
    finally:
        shutil.rmtree(backup, ignore_errors=True)
    for rel in backed:
        _prune_empty(path, (path / rel).parent)


@contextmanager
def keeping_previous(path: str | os.PathLike, owned: Sequence[str]) -> Iterator[None]:
    """For a command that rewrites the ``owned`` entries of ``path`` in place (demo's ``run/``): they are
    moved aside for its span, removed when it succeeds and put back, over what it wrote under those names,
    when it fails."""
    path = Path(path)
    backup = path / f"{BACKUP}{uuid.uuid4().hex[:8]}"

    def names() -> list[str]:
        return [
            e.name
            for e in path.iterdir()
            if e.name != MARKER and e != backup and any(fnmatch.fnmatchcase(e.name, p) for p in owned)
        ]

    previous = names()
    for name in previous:
        _move(path / name, backup / name)
    try:
        yield
    except BaseException:
        for name in names():
            _remove(path / name)
        for name in previous:
            _move(backup / name, path / name)
        raise
    finally:
        shutil.rmtree(backup, ignore_errors=True)


def _move(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.is_dir() and not target.is_symlink():  # a folder entry of a legacy output, moved whole
        shutil.rmtree(target)
    os.replace(source, target)


def _prune_empty(root: Path, folder: Path) -> None:
    """Remove ``folder`` and its parents below ``root`` while they are empty (the old output's folders)."""
    while folder != root and root in folder.parents and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
        folder = folder.parent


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
    resolved = _real(path)
    suffixes = {s.lower() for s in input_suffixes}
    for item in inputs:
        item = _real(Path(item))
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


def _exists(path: Path) -> bool:
    return path.exists() or path.is_symlink()


def _real(path: Path) -> Path:
    """``path`` with its links resolved as far as they lead (a link loop stays a name, never raises)."""
    return Path(os.path.realpath(path))
