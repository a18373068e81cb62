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
    if R.size != 9 or t.size != 3:
        raise ValueError(f"rows[{index}]: R has {R.size} values and t {t.size}; expected 9 (3x3) and 3")
    if not (
        np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and math.isfinite(score) and math.isfinite(time)
    ):
        raise ValueError(f"rows[{index}]: R, t, score and time must be finite")
    if min(ids) < 0:
        raise ValueError(f"rows[{index}]: ids {ids} must be non-negative")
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
    """Read a BOP19 results file into dicts with int ids, float score/time, R (3, 3) and t (3,) float64."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found; expected a BOP19 results CSV ({HEADER})")
    rows = []
    with open(path, encoding="utf-8") as f:
        for line_no, line in enumerate(f, start=1):
            line = line.strip()
            if not line or (line_no == 1 and line == HEADER):
                continue
            fields = line.split(",")
            try:
                if len(fields) != 7:
                    raise ValueError(f"{len(fields)} comma-separated fields")
                R = np.array(fields[4].split(), dtype=np.float64)
                t = np.array(fields[5].split(), dtype=np.float64)
                if R.size != 9 or t.size != 3:
                    raise ValueError(f"R has {R.size} values and t {t.size}")
                rows.append(
                    {
                        "scene_id": int(fields[0]),
                        "im_id": int(fields[1]),
                        "obj_id": int(fields[2]),
                        "score": float(fields[3]),
                        "R": R.reshape(3, 3),
                        "t": t,
                        "time": float(fields[6]),
                    }
                )
            except ValueError as exc:
                raise ValueError(
                    f"{path}:{line_no}: {exc}; expected 7 fields {HEADER} with 9 space-separated numbers "
                    "in R and 3 in t"
                ) from None
    return rows
