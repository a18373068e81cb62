"""Per-object score tables with their mean, laid out like the paper's Tables 1-3 and S3.

Table 1 (LM) and Table 2 (LM-O): objects as columns, ADD(-S) per object and ``Avg.``
(:func:`render_markdown` with ``transpose=True``). Table S3 (YCB-V): one row per object with ADD(-S), AUC of
ADD-S and AUC of ADD(-S), then ``Avg.``; Table 3 is that last row.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from cov2pose.data.bop_objects import PAPER_OBJECT_IDS, object_name, symmetric_obj_ids
from cov2pose.metrics.auc import vocap_auc
from cov2pose.metrics.pose_errors import accuracy_percent, is_pose_correct

ADD_S = "ADD(-S)"
AUC_ADDS = "AUC of ADD-S"
AUC_ADD_S = "AUC of ADD(-S)"

PAPER_TABLE_METRICS: dict[str, tuple[str, ...]] = {
    "lm": (ADD_S,),
    "lmo": (ADD_S,),
    "ycbv": (ADD_S, AUC_ADDS, AUC_ADD_S),
}


def object_scores(
    add_errors,
    adi_errors,
    diameter: float,
    symmetric: bool,
    threshold: float = 0.1,
    auc_max_threshold: float = 0.1,
    unit_in_metres: float = 1e-3,
) -> dict[str, float]:
    """The paper's three scores of one object from its per-image ADD and ADI errors.

    Args:
        add_errors, adi_errors: (N,) errors in the dataset's unit (BOP: mm).
        diameter: model diameter in the same unit.
        symmetric: whether ADD(-S) uses ADI for this object.
        unit_in_metres: size of that unit in metres (mm: 1e-3), for the AUC whose maximum is in metres.

    Returns ``{ADD_S: %, AUC_ADDS: %, AUC_ADD_S: %}``.
    """
    add_errors = np.asarray(add_errors, dtype=np.float64).reshape(-1)
    adi_errors = np.asarray(adi_errors, dtype=np.float64).reshape(-1)
    if add_errors.shape != adi_errors.shape:
        raise ValueError(
            f"add_errors and adi_errors: expected the same length, got {add_errors.size} and "
            f"{adi_errors.size}"
        )
    add_s = adi_errors if symmetric else add_errors
    return {
        ADD_S: accuracy_percent(is_pose_correct(add_s, diameter, threshold)),
        AUC_ADDS: vocap_auc(adi_errors * unit_in_metres, auc_max_threshold),
        AUC_ADD_S: vocap_auc(add_s * unit_in_metres, auc_max_threshold),
    }


def per_object_table(
    per_object: Mapping[int, Mapping[str, float]],
    dataset: str | None = None,
    metrics: Sequence[str] | None = None,
    symmetric_ids: frozenset[int] | None = None,
) -> list[dict]:
    """Rows ``{"obj_id", "name", "symmetric", <metric>: value}`` in the paper's object order, then ``Avg.``.

    Args:
        per_object: ``{obj_id: {metric: value}}``, e.g. from :func:`object_scores`.
        dataset: ``lm``, ``lmo``, ``ycbv`` (paper order and names) or None (sorted ids, ``obj_XXXXXX``).
        metrics: columns; default the paper's for ``dataset`` or every metric of the first object.
        symmetric_ids: override the symmetric flags (default bop_toolkit's list for ``dataset``).

    The ``Avg.`` row (``obj_id`` None) is the plain mean over the listed objects, as in the paper.
    """
    if not per_object:
        raise ValueError("per_object: expected scores for at least one object")
    key = (dataset or "").lower()
    if metrics is None:
        metrics = PAPER_TABLE_METRICS.get(key, tuple(next(iter(per_object.values())).keys()))
    order = [i for i in PAPER_OBJECT_IDS.get(key, ()) if i in per_object]
    order += sorted(i for i in per_object if i not in order)
    if symmetric_ids is None:
        try:
            symmetric_ids = symmetric_obj_ids(key)
        except ValueError:
            symmetric_ids = frozenset()
    rows = []
    for obj_id in order:
        scores = per_object[obj_id]
        missing = [m for m in metrics if m not in scores]
        if missing:
            raise ValueError(f"per_object[{obj_id}]: missing metric(s) {missing}; has {sorted(scores)}")
        rows.append(
            {
                "obj_id": int(obj_id),
                "name": object_name(key, obj_id),
                "symmetric": obj_id in symmetric_ids,
                **{m: float(scores[m]) for m in metrics},
            }
        )
    mean = {m: float(np.mean([r[m] for r in rows])) for m in metrics}
    rows.append({"obj_id": None, "name": "Avg.", "symmetric": False, **mean})
    return rows


def render_markdown(
    rows: Sequence[Mapping], metrics: Sequence[str] | None = None, transpose: bool = False, digits: int = 1
) -> str:
    """Markdown table of :func:`per_object_table` rows; symmetric objects carry a ``*``.

    ``transpose=False``: one row per object (Table S3); ``transpose=True``: one column per object and one row
    per metric (Tables 1 and 2).
    """
    if not rows:
        raise ValueError("rows: expected at least one row")
    if metrics is None:
        metrics = [k for k in rows[0] if k not in ("obj_id", "name", "symmetric")]
    labels = [f"{r['name']}{'*' if r.get('symmetric') else ''}" for r in rows]

    def fmt(v: float) -> str:
        return f"{v:.{digits}f}"

    if transpose:
        lines = ["| Metric | " + " | ".join(labels) + " |", "|---|" + "---:|" * len(rows)]
        lines += [f"| {m} | " + " | ".join(fmt(r[m]) for r in rows) + " |" for m in metrics]
    else:
        lines = ["| Object | " + " | ".join(metrics) + " |", "|---|" + "---:|" * len(metrics)]
        lines += [
            f"| {label} | " + " | ".join(fmt(r[m]) for m in metrics) + " |"
            for label, r in zip(labels, rows, strict=True)
        ]
    if any(r.get("symmetric") for r in rows):
        lines.append("")
        lines.append("\\* symmetric: ADD-S (ADI) is used for ADD(-S)")
    return "\n".join(lines) + "\n"
