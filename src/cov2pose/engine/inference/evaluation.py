"""Evaluation of trained checkpoints on a dataset split: results CSV, metrics, report and pictures.

Writes into ``out_dir``::

    results.csv      BOP19 results (scene_id, im_id, obj_id, score, R, t, time)
    metrics.json     {"mean": {...}, "per_object": {"<obj_id>": {...}}, ...}; percentages for ADD(-S), AUC
                     and the BOP Challenge's AR (ar, ar_vsd, ar_mssd, ar_mspd; "mean" holds AR over all
                     targets, as BOP scores a dataset)
    report.md        the paper's table layout (LM / LM-O: objects as columns; YCB-V: one row per object)
    vis/*.png        predicted (blue) and ground-truth (green) 3D boxes; accuracy-threshold curves
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from cov2pose.engine.checkpoint import BEST_NAME, read_card, resolve_checkpoint
from cov2pose.engine.config import DataConfig
from cov2pose.engine.model_card import ModelCard

if TYPE_CHECKING:
    from cov2pose.engine.inference.prediction import PosePredictor

ADD_S_KEY = "add(-s)"
DEGENERATE_KEY = "degenerate_rotations"  # per object: poses whose rotation is the 6D fallback (score 0)
MISSED_KEY = "targets_missed"  # per object of a cropped test set: targets its detections did not cover
# what evaluate writes into --out and replaces there (the write rule of cov2pose._files)
OWNED = ("results.csv", "metrics.json", "report.md", "vis")
# the commands whose folders evaluate also writes into
EVALUATED_FOLDERS = ("train", "demo", "benchmark", "two-stage")
METRIC_CHOICES = ("add", "ar")  # evaluate --metrics: ADD(-S) family (always scored), BOP's AR (BOP data)


@dataclass
class CheckpointOnData:
    """One checkpoint to evaluate, its model card and data section, and the dataset split it is evaluated
    on."""

    path: Path
    card: ModelCard
    data: DataConfig
    dataset: Any

    @property
    def obj_id(self) -> int:
        return self.card.obj_id


@dataclass(frozen=True)
class EvaluationOptions:
    data_root: Path
    vis_dir: Path
    batch_size: int = 8
    num_vis: int = 6
    device: str = "cpu"
    progress: bool = True
    metrics: tuple[str, ...] = METRIC_CHOICES
    split: str = "test"


@dataclass
class Predictions:
    """Predicted and ground-truth poses (N, 3, 3), (N, 3) of a split, per sample its (scene_id, im_id) and
    seconds, and the (image, K) of the samples picked for pictures."""

    keys: list[tuple[int, int]] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    R_pred: Any = None
    t_pred: Any = None
    R_gt: Any = None
    t_gt: Any = None
    pictures: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    valid: Any = None  # (N,) bool: False where the rotation is the fallback of a degenerate 6D output


def find_checkpoints(path: str | Path) -> list[Path]:
    """One checkpoint, a run directory, or a training output with one ``obj_*`` run per object."""
    path = Path(path)
    if path.is_dir() and not (path / BEST_NAME).is_file():
        found = sorted(p / BEST_NAME for p in path.glob("obj_*") if (p / BEST_NAME).is_file())
        if found:
            return found
    return [resolve_checkpoint(path)]


def _open_on(path: Path, data_root: Path, split: str) -> CheckpointOnData:
    """The checkpoint at ``path`` with the split of ``data_root`` it is evaluated on (no transform yet)."""
    from cov2pose.engine.training.datamodule import build_dataset

    card = read_card(path)
    # only the data section of the training config: the rest may be of an older config schema
    if not isinstance(card.training_config.get("data"), dict):
        raise ValueError(f"{path}: model card without the data section of its training config")
    data = DataConfig.from_dict(card.training_config["data"], source=f"{path}: config data")
    data = data.replace(root=str(data_root))
    obj_id = card.obj_id
    try:
        dataset = build_dataset(data, split, obj_id, None, test=True)
    except ValueError as exc:
        if data.kind == "bop" and "no usable annotated instance" in str(exc):
            raise ValueError(
                f"{data_root}: split {split!r} has no instance of object {obj_id}, the object the checkpoint "
                f"was made for ({exc})"
            ) from exc
        raise
    return CheckpointOnData(path, card, data, dataset)


def _check_fits(target: CheckpointOnData, data_root: Path) -> None:
    """A BOP split must hold the checkpoint's object, with valid K and the image size it was trained on."""
    from cov2pose.data.bop import check_same_object
    from cov2pose.engine.training.datamodule import check_intrinsics, first_sample_info

    info = first_sample_info(target.dataset)
    if target.data.kind != "bop":
        return
    card = target.card
    check_same_object(data_root, target.obj_id, card.diameter, target.path)
    check_intrinsics(info["K"], f"{info['image_path']} (scene_camera.json of {data_root})")
    trained_K = np.asarray(card.K, dtype=np.float64).reshape(3, 3) if card.K else None
    if trained_K is not None and not np.allclose(info["K"], trained_K, rtol=1e-5, atol=1e-3):
        raise ValueError(
            f"{info['image_path']}: the camera K of {data_root} ({np.round(info['K'], 3).tolist()}) is not "
            f"the one {target.path} was trained with ({np.round(trained_K, 3).tolist()}); translations "
            "would be wrong"
        )
    if card.image_size and tuple(info["orig_size"]) != card.image_size:
        raise ValueError(
            f"{info['image_path']}: images are {info['orig_size'][1]}x{info['orig_size'][0]} (WxH) but "
            f"{target.path} was trained on {card.image_size[1]}x{card.image_size[0]} images"
        )


def open_checkpoints(checkpoint: str | Path, data_root: Path, split: str) -> list[CheckpointOnData]:
    """Every checkpoint at ``checkpoint`` opened on its dataset, checked before the first forward pass: a bad
    object or split fails at once."""
    targets = [_open_on(path, data_root, split) for path in find_checkpoints(checkpoint)]
    kinds = {t.data.kind for t in targets}
    if len(kinds) != 1:
        raise ValueError(f"{checkpoint}: checkpoints of different dataset kinds {sorted(kinds)}")
    for target in targets:
        _check_fits(target, data_root)
    return targets


def evaluate(
    checkpoint: str | Path,
    data_root: str | Path,
    out_dir: str | Path,
    split: str = "test",
    batch_size: int = 8,
    num_vis: int = 6,
    device: str = "cpu",
    progress: bool = True,
    metrics: str | Sequence[str] = METRIC_CHOICES,
) -> dict[str, Any]:
    """Evaluate every checkpoint found at ``checkpoint`` on ``data_root``/``split``; returns metrics.json.

    ``metrics``: names of METRIC_CHOICES (or one comma-separated string); ADD(-S) is always scored, ``ar``
    adds the BOP Challenge's AR on BOP datasets."""
    from cov2pose._files import check_output_dir, writing_into
    from cov2pose._typed_config import check_int
    from cov2pose.engine.training.datamodule import check_data_root
    from cov2pose.engine.training.device import resolve_device

    check_int("--batch-size", batch_size, 1)
    check_int("--num-vis", num_vis, 0)
    chosen = parse_metrics(metrics)
    data_root, out_dir = Path(data_root), Path(out_dir)
    device = str(resolve_device(device))
    check_output_dir(out_dir, "evaluate", accept=EVALUATED_FOLDERS)
    check_data_root(data_root, "--data")
    targets = open_checkpoints(checkpoint, data_root, split)
    # written into a staging folder and swapped in at the end: a failed run leaves the last results in place
    with writing_into(out_dir, "evaluate", OWNED, accept=EVALUATED_FOLDERS) as staging:
        options = EvaluationOptions(
            data_root, staging / "vis", batch_size, num_vis, device, progress, chosen, split
        )
        options.vis_dir.mkdir(parents=True, exist_ok=True)
        results = {t.obj_id: _evaluate_object(t, options) for t in targets}
        return _write_outputs(staging, targets, split, data_root, results)


def _write_outputs(out_dir: Path, targets, split: str, data_root: Path, results: dict) -> dict[str, Any]:
    """results.csv, metrics.json, vis/accuracy_curves.png and report.md of an evaluation; returns metrics."""
    from cov2pose._files import write_text_atomic
    from cov2pose.data.results import write_results_csv

    write_results_csv(out_dir / "results.csv", [row for r in results.values() for row in r["rows"]])
    metrics = {
        "dataset": targets[0].card.dataset or targets[0].data.name,
        "kind": targets[0].data.kind,
        "split": split,
        "data_root": str(data_root),
        "checkpoints": {str(t.obj_id): str(t.path) for t in targets},
        "mean": mean_over_objects({obj: r["scores"] for obj, r in results.items()}),
        "per_object": {str(obj): r["scores"] for obj, r in sorted(results.items())},
    }
    add_dataset_ar(metrics, results)
    if metrics["kind"] == "bop":
        from cov2pose.data.object_crop import crop_provenance

        boxes = crop_provenance(data_root, split)[0]
        if boxes is not None:
            metrics["crop_boxes"] = boxes
    write_text_atomic(out_dir / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    relative_errors = {
        f"obj {obj}": r["relative_errors"] for obj, r in results.items() if "relative_errors" in r
    }
    if relative_errors:
        from cov2pose.viz import plot_accuracy_curves

        plot_accuracy_curves(relative_errors, out_dir / "vis" / "accuracy_curves.png")
    write_text_atomic(out_dir / "report.md", render_report(metrics))
    return metrics


def mean_over_objects(per_object: dict[Any, dict[str, Any]]) -> dict[str, float]:
    """The mean over objects of each numeric score that every object of ``per_object`` has (not the counts,
    flags, diameters)."""
    skip = ("count", "symmetric", "diameter_mm", DEGENERATE_KEY, MISSED_KEY)
    first = next(iter(per_object.values()))
    keys = [
        k
        for k, v in first.items()
        if k not in skip
        and isinstance(v, (int, float))
        and not isinstance(v, bool)
        and all(k in s for s in per_object.values())
    ]
    return {k: float(np.mean([float(s[k]) for s in per_object.values()])) for k in keys}


def _evaluate_object(target: CheckpointOnData, options: EvaluationOptions) -> dict[str, Any]:
    """Predict the split with one checkpoint: {"rows": results-CSV rows, "scores", ["relative_errors"]}."""
    from cov2pose.engine.inference.prediction import PosePredictor

    predictor = PosePredictor(target.path, device=options.device)  # its digest checked
    predictions = _predict_split(predictor, target, options)
    found = predictions
    rows = [  # a fallback rotation (degenerate 6D output) is reported with score 0
        {"scene_id": s, "im_id": i, "obj_id": target.obj_id, "score": float(ok), "R": R, "t": t, "time": sec}
        for (s, i), R, t, sec, ok in zip(
            found.keys, found.R_pred, found.t_pred, found.times, found.valid, strict=True
        )
    ]
    result: dict[str, Any] = {"rows": rows}
    kind = target.data.kind
    if kind == "bop":
        scores, result["relative_errors"] = _bop_scores(target, options.data_root, predictions)
    else:
        scores = _camera_scores(kind, predictions)
    if kind == "bop" and "ar" in options.metrics:
        result["ar_counts"], result["vsd_unavailable"] = _ar_scores(target, options, found, rows)
        scores.update(result["ar_counts"].scores())
    scores["count"] = len(rows)
    scores[DEGENERATE_KEY] = int((~predictions.valid).sum())
    result["scores"] = scores
    if kind == "bop":
        from cov2pose.data.object_crop import crop_provenance

        count_missed_targets(
            result, crop_provenance(options.data_root, options.split)[1].get(target.obj_id, 0)
        )
    _save_pictures(target, predictions, options.vis_dir)
    return result


RECALL_KEYS = (ADD_S_KEY, "auc_add-s", "auc_add(-s)", "add", "add-s")


def count_missed_targets(result: dict[str, Any], missed: int) -> None:
    """Targets that a cropped dataset's detections missed (they have no image to estimate from) count as
    failures in every recall, as the BOP evaluator counts a target without an estimate; the error
    statistics stay those of the estimates made."""
    if not missed:
        return
    scores = result["scores"]
    made = scores["count"]
    for key in RECALL_KEYS:
        scores[key] *= made / (made + missed)
    if "ar_counts" in result:
        counts = result["ar_counts"]
        result["ar_counts"] = dataclasses.replace(counts, targets=counts.targets + missed)
        scores.update(result["ar_counts"].scores())
    scores[MISSED_KEY] = missed


def _predict_split(
    predictor: PosePredictor, target: CheckpointOnData, options: EvaluationOptions
) -> Predictions:
    """Run the predictor over the split: poses in the dataset's unit, seconds per image, picture samples."""
    from torch.utils.data import DataLoader
    from tqdm.auto import tqdm

    from cov2pose.data.transforms import collate_samples

    dataset = target.dataset
    dataset.transform = _KeepOriginal(predictor.transform)
    loader = DataLoader(dataset, batch_size=options.batch_size, shuffle=False, collate_fn=collate_samples)
    count = min(options.num_vis, len(dataset))
    picture_at = set(np.linspace(0, len(dataset) - 1, num=count).round().astype(int).tolist())
    out: dict[str, list[Any]]
    found, out = Predictions(), {"R_pred": [], "t_pred": [], "R_gt": [], "t_gt": [], "valid": []}
    desc = f"evaluate obj {target.obj_id}"
    for batch in tqdm(loader, desc=desc, unit="batch", disable=not options.progress, leave=False):
        poses = predictor.predict_poses(batch["image"])
        out["R_pred"].append(poses.R)
        out["t_pred"].append(poses.t)
        out["valid"].append(poses.valid)
        out["R_gt"].append(batch["R"].double().numpy())
        out["t_gt"].append(batch["t"].double().numpy())
        for i in range(len(batch["R"])):
            if len(found.keys) in picture_at:
                found.pictures[len(found.keys)] = (batch["original"][i], batch["K"][i].double().numpy())
            found.keys.append((int(batch["scene_id"][i]), int(batch["im_id"][i])))
            found.times.append(poses.seconds_per_image)
    for name, chunks in out.items():
        setattr(found, name, np.concatenate(chunks))
    return found


class _KeepOriginal:
    """Transform wrapper that keeps the uint8 original image (for drawing) beside the network input."""

    def __init__(self, transform):
        self.transform = transform

    def __call__(self, sample: dict) -> dict:
        original = sample["image"]
        sample = {k: v for k, v in sample.items() if k != "mask"}
        out = self.transform(sample)
        out["original"] = original
        return out


def _bop_scores(
    target: CheckpointOnData, data_root: Path, found: Predictions
) -> tuple[dict[str, Any], np.ndarray]:
    """ADD(-S), AUCs and error statistics of one object, and its ADD(-S) errors relative to the diameter."""
    from cov2pose.data.bop import load_model_points

    card = target.card
    points = np.asarray(load_model_points(data_root, target.obj_id), dtype=np.float64)
    # card.diameter is None for a BOP card without a diameter (float(None) raises): to narrow here
    diameter = float(card.diameter)  # type: ignore[arg-type]
    poses = (found.R_pred, found.t_pred, found.R_gt, found.t_gt)
    return pose_scores(*poses, points, diameter, card.symmetric, card.symmetries)


def pose_scores(
    R_pred: np.ndarray,
    t_pred: np.ndarray,
    R_gt: np.ndarray,
    t_gt: np.ndarray,
    points: np.ndarray,
    diameter: float,
    symmetric: bool,
    symmetries: dict | None,
) -> tuple[dict[str, Any], np.ndarray]:
    """metrics.json's ADD(-S), AUCs and error statistics of N estimated poses (R (N, 3, 3), t (N, 3) mm)
    against the true ones, and the ADD(-S) errors (N,) relative to the diameter. ``points`` (P, 3) mm: the
    model; ``symmetric``: ADD-S for ADD(-S); ``symmetries`` (:func:`symmetry_rotations`): the rotation
    error is the least over them."""
    from cov2pose.metrics import add_batch, adi_batch, object_scores, translation_error

    poses = (R_pred, t_pred, R_gt, t_gt)
    add_err, adi_err = add_batch(*poses, points), adi_batch(*poses, points)
    paper = object_scores(add_err, adi_err, diameter, symmetric)
    rot = _rotation_error_deg(R_pred, R_gt, symmetries if symmetric else None)
    trans = np.asarray(translation_error(t_pred, t_gt))
    add_s = adi_err if symmetric else add_err
    scores = {
        ADD_S_KEY: float(paper["ADD(-S)"]),
        "auc_add-s": float(paper["AUC of ADD-S"]),
        "auc_add(-s)": float(paper["AUC of ADD(-S)"]),
        "add": float((add_err < 0.1 * diameter).mean() * 100.0),
        "add-s": float((adi_err < 0.1 * diameter).mean() * 100.0),
        "rotation_error_deg_mean": float(rot.mean()),
        "rotation_error_deg_median": float(np.median(rot)),
        "translation_error_mm_mean": float(trans.mean()),
        "translation_error_mm_median": float(np.median(trans)),
        "depth_error_mm_mean": float(np.abs(t_pred[:, 2] - t_gt[:, 2]).mean()),
        "symmetric": symmetric,
        "rotation_error_up_to_symmetry": bool(symmetric and symmetries),
        "diameter_mm": diameter,
    }
    return scores, add_s / diameter


def parse_metrics(metrics: str | Sequence[str]) -> tuple[str, ...]:
    """``"add,ar"`` or ``["add", "ar"]`` -> ("add", "ar"); unknown names raise a one-line ValueError."""
    names = metrics.split(",") if isinstance(metrics, str) else list(metrics)
    names = [str(n).strip().lower() for n in names if str(n).strip()]
    unknown = sorted(set(names) - set(METRIC_CHOICES))
    if unknown or not names:
        raise ValueError(
            f"--metrics {metrics!r}: expected a comma-separated subset of {','.join(METRIC_CHOICES)}"
        )
    return tuple(n for n in METRIC_CHOICES if n in names)


def _ar_scores(target: CheckpointOnData, options: EvaluationOptions, found: Predictions, rows: list[dict]):
    """BOP AR counts of one object's estimates (the rows of results.csv) and why VSD is missing (or None)."""
    from cov2pose.engine.inference.bop_ar import object_recall_counts

    scores = np.array([row["score"] for row in rows])
    return object_recall_counts(
        options.data_root, options.split, target.obj_id, found.keys, found.R_pred, found.t_pred, scores
    )


def add_dataset_ar(metrics: dict[str, Any], results: dict) -> None:
    """AR over all targets of the evaluated objects into metrics["mean"] (BOP's per-dataset recall adds up
    true positives and targets, it is not a mean over objects) and, if so, why VSD is missing."""
    counted = [r["ar_counts"] for r in results.values() if "ar_counts" in r]
    if not counted:
        return
    total = counted[0]
    for counts in counted[1:]:
        total = total + counts
    from cov2pose.engine.inference.bop_ar import AR_KEYS

    for key in AR_KEYS:
        metrics["mean"].pop(key, None)
    metrics["mean"].update(total.scores())
    metrics["ar_targets"] = int(total.targets)
    reasons = sorted({r["vsd_unavailable"] for r in results.values() if r.get("vsd_unavailable")})
    if reasons:
        metrics["vsd_unavailable"] = "; ".join(reasons)


def _rotation_error_deg(
    R_pred: np.ndarray | torch.Tensor, R_gt: np.ndarray | torch.Tensor, symmetries: dict | None
) -> np.ndarray:
    """Angle of R_pred^T R_gt in degrees; for an object with declared symmetries (the checkpoint's
    ``card.symmetries``) the least angle over them, since the plain angle of a symmetric object's
    pose measures an ambiguity, not an error. Without symmetries it is the plain geodesic angle."""
    from cov2pose.pose import symmetric_geodesic_distance, symmetry_tensors

    discrete, axis = symmetry_tensors(symmetries, torch.float64)
    R_pred, R_gt = (torch.as_tensor(R, dtype=torch.float64) for R in (R_pred, R_gt))
    return np.degrees(symmetric_geodesic_distance(R_pred, R_gt, discrete, axis).numpy())


def _camera_scores(kind: str, found: Predictions) -> dict[str, Any]:
    """Median rotation error, and PoseNet's (Cambridge) or the SPEED+ scores."""
    from cov2pose.metrics import camera_pose_errors, matrix_to_quaternion, rotation_error_deg, speedplus_score

    R_pred, t_pred, R_gt, t_gt = found.R_pred, found.t_pred, found.R_gt, found.t_gt
    q_pred, q_gt = matrix_to_quaternion(R_pred), matrix_to_quaternion(R_gt)
    rot = np.asarray(rotation_error_deg(R_pred, R_gt))
    scores: dict[str, Any] = {"rotation_error_deg_median": float(np.median(rot))}
    if kind == "cambridge":
        # camera centres c = -R^T t from world-to-camera (R, t), as PoseNet reports positions
        c_pred = -np.einsum("nji,nj->ni", R_pred, t_pred)
        c_gt = -np.einsum("nji,nj->ni", R_gt, t_gt)
        median_t, median_r = camera_pose_errors(c_pred, q_pred, c_gt, q_gt)
        scores.update(median_translation_m=float(median_t), median_rotation_deg=float(median_r))
    elif kind == "speedplus":
        scores.update({k: float(v) for k, v in speedplus_score(q_pred, t_pred, q_gt, t_gt).items()})
    return scores


def _save_pictures(target: CheckpointOnData, found: Predictions, vis_dir: Path) -> None:
    """The picked samples with predicted (blue) and ground-truth (green) 3D boxes (BOP objects only)."""
    from cov2pose.viz import box_corners_from_models_info, save_pose_visualisation

    box = target.card.box
    if not box:
        return
    corners = box_corners_from_models_info(box)
    for n, (image, K) in found.pictures.items():
        scene_id, im_id = found.keys[n]
        name = f"obj{target.obj_id:06d}_scene{scene_id:06d}_im{im_id:06d}.png"
        pred, gt = (found.R_pred[n], found.t_pred[n]), (found.R_gt[n], found.t_gt[n])
        save_pose_visualisation(
            vis_dir / name, np.asarray(image), K, corners, *pred, *gt, label=f"obj {target.obj_id}"
        )


def render_report(metrics: dict[str, Any]) -> str:
    """report.md: the paper's table layout for the dataset, plus error statistics per object."""
    from cov2pose.metrics import render_markdown
    from cov2pose.metrics.tables import per_object_table

    dataset = str(metrics["dataset"])
    lines = [f"# Cov2Pose evaluation: {dataset} / {metrics['split']}", ""]
    per_object = {int(k): v for k, v in metrics["per_object"].items()}
    if metrics["kind"] == "bop":
        ycbv = dataset.lower() == "ycbv"
        table_metrics = {"ADD(-S)": ADD_S_KEY, "AUC of ADD-S": "auc_add-s", "AUC of ADD(-S)": "auc_add(-s)"}
        chosen = list(table_metrics) if ycbv else ["ADD(-S)"]
        scores = {k: {m: v[table_metrics[m]] for m in chosen} for k, v in per_object.items()}
        symmetric = frozenset(k for k, v in per_object.items() if v.get("symmetric"))
        rows = per_object_table(scores, dataset=dataset, metrics=chosen, symmetric_ids=symmetric)
        lines += [
            "ADD(-S): percentage of test poses whose mean model-point distance (ADD; ADD-S for symmetric "
            "objects) is below 10% of the object diameter." + (" AUC up to 10 cm (PoseCNN)." if ycbv else ""),
            "",
            render_markdown(rows, metrics=chosen, transpose=not ycbv),
            "",
            "| Object | test images | rotation error (deg, mean / median) "
            "| translation error (mm, mean / median) |"
            " depth error (mm, mean) |",
            "|---|---:|---:|---:|---:|",
        ]
        for obj_id, s in sorted(per_object.items()):
            mark = "*" if s.get("rotation_error_up_to_symmetry") else ""
            lines.append(f"| {obj_id}{mark} | {s['count']} | " + " | ".join(_error_cells(s)) + " |")
        if any(s.get("rotation_error_up_to_symmetry") for s in per_object.values()):
            lines += ["", "\\* rotation error up to the symmetries declared in models_info.json"]
    else:
        keys = [k for k in metrics["mean"]]
        lines += ["| Object | " + " | ".join(keys) + " |", "|---|" + "---:|" * len(keys)]
        for obj_id, s in sorted(per_object.items()):
            lines.append(f"| {obj_id} | " + " | ".join(f"{float(s[k]):.3f}" for k in keys) + " |")
    degenerate = {k: v.get(DEGENERATE_KEY, 0) for k, v in sorted(per_object.items()) if v.get(DEGENERATE_KEY)}
    if degenerate:
        lines += [
            "",
            "Degenerate rotations (the network's 6D output had no direction; results.csv holds a fallback "
            "rotation with score 0): "
            + ", ".join(f"object {k}: {n} of {per_object[k]['count']}" for k, n in degenerate.items())
            + ".",
        ]
    lines += _ar_report_lines(metrics)
    lines += _crop_report_lines(metrics, per_object)
    lines += [
        "",
        f"Estimates scored: `{metrics['results']}` (BOP19)."
        if "results" in metrics  # cov2pose score: a results CSV, no model and no pictures
        else "Pictures: `vis/` (prediction blue, ground truth green); results: `results.csv` (BOP19).",
        "",
    ]
    return "\n".join(lines)


def _error_cells(scores: dict[str, Any]) -> list[str]:
    """The error table's cells of one object; "-" where it has no estimate to take errors of."""

    def cell(*keys: str) -> str:
        return " / ".join(f"{scores[k]:.1f}" if k in scores else "-" for k in keys)

    return [
        cell("rotation_error_deg_mean", "rotation_error_deg_median"),
        cell("translation_error_mm_mean", "translation_error_mm_median"),
        cell("depth_error_mm_mean"),
    ]


def _crop_report_lines(metrics: dict[str, Any], per_object: dict[int, dict[str, Any]]) -> list[str]:
    """Where a cropped test set's boxes came from, and the targets its detections missed."""
    if "crop_boxes" not in metrics:
        return []
    lines = ["", f"Object-centred crops (cov2pose crop); the test boxes: {metrics['crop_boxes']}."]
    missed = {k: v[MISSED_KEY] for k, v in sorted(per_object.items()) if v.get(MISSED_KEY)}
    if missed:
        lines.append(
            "Targets without a detection (no crop, no estimate; counted as failures in every recall above): "
            + ", ".join(f"object {k}: {n}" for k, n in missed.items())
            + "."
        )
    return lines


def _ar_report_lines(metrics: dict[str, Any]) -> list[str]:
    """The BOP AR table (per object, then over all targets), or nothing when AR was not scored."""
    columns = {"AR": "ar", "AR_VSD": "ar_vsd", "AR_MSSD": "ar_mssd", "AR_MSPD": "ar_mspd"}
    if "ar_mssd" not in metrics["mean"]:
        return []

    def cells(scores: dict) -> str:
        return " | ".join(f"{scores[k]:.1f}" if k in scores else "n/a" for k in columns.values())

    lines = [
        "",
        "BOP Challenge Average Recall (%; AR = mean of AR_VSD, AR_MSSD, AR_MSPD; BOP toolkit's definitions, "
        f"{metrics.get('ar_targets', 0)} targets):",
        "",
        "| Object | " + " | ".join(columns) + " |",
        "|---|" + "---:|" * len(columns),
    ]
    lines += [
        f"| {k} | {cells(s)} |" for k, s in sorted(metrics["per_object"].items(), key=lambda kv: int(kv[0]))
    ]
    lines.append(f"| all targets | {cells(metrics['mean'])} |")
    if metrics.get("vsd_unavailable"):
        lines += ["", f"VSD (and so AR) unavailable: {metrics['vsd_unavailable']}."]
    return lines


def summarize(metrics: dict[str, Any], keys: Sequence[str] = (ADD_S_KEY,)) -> str:
    """One line per object and the mean, for the terminal."""
    parts = []
    for obj, scores in metrics["per_object"].items():
        parts.append(f"obj {obj}: " + ", ".join(f"{k} {scores[k]:.1f}" for k in keys if k in scores))
    parts.append("mean: " + ", ".join(f"{k} {metrics['mean'][k]:.1f}" for k in keys if k in metrics["mean"]))
    return "; ".join(parts)
