"""BOP19 results files: ``scene_id,im_id,obj_id,score,R,t,time`` as bop_toolkit's ``load_bop_results`` reads.

R: 9 numbers of the row-major object-to-camera rotation separated by spaces; t: 3 numbers in mm; time: seconds
spent on the image, -1 when unknown. BOP expects the file to be named ``METHOD_DATASET-SPLIT.csv``
(:func:`results_filename`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from cov2pose._files import write_text_atomic

HEADER = "scene_id,im_id,obj_id,score,R,t,time"


def results_filename(method: str, dataset: str, split: str = "test") -> str:
    """``METHOD_DATASET-SPLIT.csv``; BOP forbids underscores in the method name."""
    if not method or "_" in method:
        raise ValueError(f"method={method!r}: expected a non-empty name without '_' (BOP file naming)")
    return f"{method}_{dataset}-{split}.csv"


def _number(x: float) -> str:
    # repr of a Python float is the shortest string that reads back to the same double: exact round trip
    return repr(float(x))


def row_problem(ids: list[int], score: float, R: np.ndarray, t: np.ndarray, time: float) -> str | None:
    """What makes a results row unusable, or None: the one rule of the writer and the reader."""
    from cov2pose.data.checks import rotation_problem

    if R.size != 9 or t.size != 3:
        return f"R has {R.size} values and t {t.size}; expected 9 (3x3) and 3"
    if not (np.isfinite(t).all() and math.isfinite(score) and math.isfinite(time)):
        return "t, score and time must be finite"
    if min(ids) < 0:
        return f"ids {ids} must be non-negative"
    problem = rotation_problem(R.reshape(3, 3))
    return None if problem is None else f"R: {problem}"


def _format_row(row: Mapping, index: int) -> str:
    try:
        ids = [int(row[k]) for k in ("scene_id", "im_id", "obj_id")]
        R = np.asarray(row["R"], dtype=np.float64).reshape(-1)
        t = np.asarray(row["t"], dtype=np.float64).reshape(-1)
    except KeyError as exc:
        raise ValueError(
            f"rows[{index}]: missing key {exc}; expected scene_id, im_id, obj_id, R, t"
        ) from None
    score = float(row.get("score", 1.0))
    time = float(row.get("time", -1.0))
    problem = row_problem(ids, score, R, t, time)
    if problem is not None:
        raise ValueError(f"rows[{index}]: {problem}")
    return ",".join(
        [
            *map(str, ids),
            _number(score),
            " ".join(map(_number, R)),
            " ".join(map(_number, t)),
            _number(time),
        ]
    )


def write_results_csv(path: str | os.PathLike, rows: Iterable[Mapping]) -> Path:
    """Write pose estimates; each row needs scene_id, im_id, obj_id, R (3x3), t (3, mm), optional score
    (default 1.0) and time (default -1).

    The file is written to a temporary sibling and moved into place, so a bad row leaves any existing file
    intact.
    """
    lines = [HEADER] + [_format_row(row, i) for i, row in enumerate(rows)]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_results_csv(path: str | os.PathLike) -> list[dict]:
    """Read a BOP19 results file into dicts with int ids, float score/time, R (3, 3) and t (3,) float64.

    Every row is checked as :func:`write_results_csv` checks it (:func:`row_problem`); a bad one raises
    naming the file and line."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found; expected a BOP19 results CSV ({HEADER})")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}); expected a CSV"
        ) from None
    rows = []
    for line_no, line in enumerate(lines, start=1):
        line = line.strip()
        if line and not (line_no == 1 and line == HEADER):
            rows.append(_parse_row(line, path, line_no))
    return rows


def _parse_row(line: str, path: Path, line_no: int) -> dict:
    fields = line.split(",")
    try:
        if len(fields) != 7:
            raise ValueError(f"{len(fields)} comma-separated fields")
        ids = [int(f) for f in fields[:3]]
        R = np.array(fields[4].split(), dtype=np.float64)
        t = np.array(fields[5].split(), dtype=np.float64)
        score, time = float(fields[3]), float(fields[6])
    except ValueError as exc:
        raise ValueError(
            f"{path}:{line_no}: {exc}; expected 7 fields {HEADER} with 9 space-separated numbers "
            "in R and 3 in t"
        ) from None
    problem = row_problem(ids, score, R, t, time)
    if problem is not None:
        raise ValueError(f"{path}:{line_no}: {problem}")
    scene_id, im_id, obj_id = ids
    return {
        "scene_id": scene_id,
        "im_id": im_id,
        "obj_id": obj_id,
        "score": score,
        "R": R.reshape(3, 3),
        "t": t,
        "time": time,
    }
