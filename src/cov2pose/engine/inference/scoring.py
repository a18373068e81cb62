"""Scores of a BOP19 results CSV on a BOP split: any method's estimates, no model or checkpoint needed.

What the BOP toolkit does with a submission, with the project's metrics (``cov2pose score``): ADD(-S), its
AUCs, the rotation / translation errors and the BOP Challenge's AR (VSD, MSSD, MSPD), in metrics.json's
layout of :func:`cov2pose.engine.inference.evaluation.evaluate`.

Targets: those of :func:`cov2pose.engine.inference.bop_ar.split_targets` (test_targets_bop19.json for a
``test*`` split, else every annotated instance). For ADD(-S) each target image takes its estimates with the
highest scores, up to its instance count, and each of them the not yet matched annotated instance it is
nearest to (ADD(-S) error); AR matches as the toolkit does. A target without an estimate counts as a failure
in every recall (the error statistics are those of the estimates scored); estimates of other images or
objects are left out and counted (``estimates_not_scored``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cov2pose.engine.inference.evaluation import METRIC_CHOICES, RECALL_KEYS


def score_results(
    results: str | os.PathLike | Iterable[Mapping[str, Any]],
    data_root: str | os.PathLike,
    split: str = "test",
    objects: Sequence[int] | None = None,
    metrics: str | Sequence[str] = METRIC_CHOICES,
    dataset: str | None = None,
) -> dict[str, Any]:
    """metrics.json of the estimates ``results`` (a BOP19 CSV or its rows, :func:`read_results_csv`) on
    ``data_root``/``split``. ``objects``: those to score (default: every object of models_info.json with a
    target in the split); ``dataset``: the name that picks the toolkit's list of ADD-S objects (default: the
    folder's name; an unknown one reads the symmetries of models_info.json)."""
    from cov2pose.data.bop_io import load_models_info
    from cov2pose.data.results import read_results_csv
    from cov2pose.engine.inference.evaluation import add_dataset_ar, mean_over_objects, parse_metrics
    from cov2pose.engine.training.datamodule import check_data_root

    chosen = parse_metrics(metrics)
    root = check_data_root(Path(data_root), "--data")
    named = isinstance(results, (str, os.PathLike))
    rows: list[Mapping[str, Any]]
    if isinstance(results, (str, os.PathLike)):
        rows = list(read_results_csv(results))
    else:
        rows = list(results)
    infos = load_models_info(root)
    unknown = sorted(set(objects or ()) - set(infos))
    if unknown:
        raise ValueError(f"objects {unknown}: not in {root}'s models_info.json (objects: {sorted(infos)})")
    name = dataset or root.resolve().name
    scored: dict[int, dict[str, Any]] = {}
    for obj_id in sorted(objects or infos):
        result = _score_object(root, split, obj_id, [r for r in rows if r["obj_id"] == obj_id], chosen, name)
        if result is None and objects:
            raise ValueError(f"{root / split}: object {obj_id} has no target to score")
        if result is not None:
            scored[obj_id] = result
    if not scored:
        raise ValueError(f"{root / split}: no targets of objects {sorted(objects or infos)}")
    out: dict[str, Any] = {
        "dataset": name,
        "kind": "bop",
        "split": split,
        "data_root": str(root),
        "results": str(results) if named else "(rows)",
        "mean": mean_over_objects({obj: r["scores"] for obj, r in scored.items()}),
        "per_object": {str(obj): r["scores"] for obj, r in scored.items()},
        "estimates_not_scored": len(rows) - sum(r["scores"]["count"] for r in scored.values()),
    }
    add_dataset_ar(out, scored)
    return out


def _score_object(
    root: Path, split: str, obj_id: int, rows: list[Mapping[str, Any]], chosen: Sequence[str], dataset: str
) -> dict[str, Any] | None:
    """{"scores", ["ar_counts", "vsd_unavailable"]} of one object's estimates; None if it has no target."""
    from cov2pose.data.bop_objects import object_model_info
    from cov2pose.engine.inference.bop_ar import object_recall_counts, split_targets
    from cov2pose.engine.inference.evaluation import count_missed_targets, pose_scores

    keys = [(int(r["scene_id"]), int(r["im_id"])) for r in rows]
    found = split_targets(root, split, obj_id, keys)
    targets = found[0]
    total = sum(t.inst_count for t in targets)
    if total == 0:
        return None
    info = object_model_info(root, obj_id, dataset)
    symmetric = bool(info["symmetric"])
    pairs = [pair for t in targets for pair in _match(t, rows, info["points"], symmetric)]
    if pairs:
        R, t = _poses([rows[i] for i, _ in pairs])
        R_gt, t_gt = np.stack([g.R for _, g in pairs]), np.stack([g.t for _, g in pairs])
        scores, _ = pose_scores(
            R, t, R_gt, t_gt, info["points"], info["diameter"], symmetric, info["symmetries"]
        )
    else:  # no estimate of any target: every recall 0, no error statistics
        scores = {**dict.fromkeys(RECALL_KEYS, 0.0), "symmetric": symmetric, "diameter_mm": info["diameter"]}
    scores["count"] = len(pairs)
    result: dict[str, Any] = {"scores": scores}
    count_missed_targets(result, total - len(pairs))
    if "ar" in chosen:
        R_all, t_all = _poses(rows)
        confidences = np.array([float(r.get("score", 1.0)) for r in rows])
        counts, result["vsd_unavailable"] = object_recall_counts(
            root, split, obj_id, keys, R_all, t_all, confidences, split_found=found
        )
        result["ar_counts"] = counts
        scores.update(counts.scores())
    return result


def _match(
    target, rows: list[Mapping[str, Any]], points: np.ndarray, symmetric: bool
) -> list[tuple[int, Any]]:
    """(row index, annotated instance) pairs of one target image: the highest-scored estimates, up to its
    instance count, each with the nearest instance not yet taken (ADD-S error if ``symmetric``, else ADD)."""
    from cov2pose.metrics import add_batch, adi_batch

    error = adi_batch if symmetric else add_batch
    ranked = sorted(target.estimates, key=lambda i: -float(rows[i].get("score", 1.0)))[: target.inst_count]
    free, pairs = list(target.gts), []
    for i in ranked:
        if not free:
            break
        R, t = _poses([rows[i]])
        errors = [float(error(R, t, g.R[None], g.t[None], points)[0]) for g in free] if len(free) > 1 else [0]
        pairs.append((i, free.pop(int(np.argmin(errors)))))
    return pairs


def _poses(rows: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (N, 3, 3) and translations (N, 3) mm of results rows, float64."""
    R = np.array([np.asarray(r["R"], dtype=np.float64).reshape(3, 3) for r in rows]).reshape(-1, 3, 3)
    t = np.array([np.asarray(r["t"], dtype=np.float64).reshape(3) for r in rows]).reshape(-1, 3)
    return R, t
