"""Evaluation of trained checkpoints on a dataset split: results CSV, metrics, report and pictures.

Writes into ``out_dir``::

    results.csv      BOP19 results (scene_id, im_id, obj_id, score, R, t, time)
    metrics.json     {"mean": {...}, "per_object": {"<obj_id>": {...}}, ...}; percentages for ADD(-S) and AUC
    report.md        the paper's table layout (LM / LM-O: objects as columns; YCB-V: one row per object)
    vis/*.png        predicted (blue) and ground-truth (green) 3D boxes; accuracy-threshold curves
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cov2pose.engine.checkpoint import BEST_NAME, read_metadata, resolve_checkpoint

ADD_S_KEY = "add(-s)"


def find_checkpoints(path: str | Path) -> list[Path]:
    """One checkpoint, a run directory, or a training output with one ``obj_*`` run per object."""
    path = Path(path)
    if path.is_dir() and not (path / BEST_NAME).is_file():
        found = sorted(p / BEST_NAME for p in path.glob("obj_*") if (p / BEST_NAME).is_file())
        if found:
            return found
    return [resolve_checkpoint(path)]


def _dataset_for(meta: dict[str, Any], data_root: str | Path, split: str, transform):
    from cov2pose.engine.datamodule import build_dataset

    cfg = json.loads(json.dumps(meta["config"]))  # a private copy
    cfg["data"]["root"] = str(data_root)
    obj_id = int(meta["obj_id"])
    try:
        return build_dataset(cfg, split, obj_id, transform, test=True)
    except ValueError as exc:
        if cfg["data"]["kind"] == "bop" and "no usable annotated instance" in str(exc):
            raise ValueError(
                f"{data_root}: split {split!r} has no instance of object {obj_id}, the object the checkpoint "
                f"was made for ({exc})"
            ) from exc
        raise


def evaluate(
    checkpoint: str | Path,
    data_root: str | Path,
    out_dir: str | Path,
    split: str = "test",
    batch_size: int = 8,
    num_vis: int = 6,
    device: str = "cpu",
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate every checkpoint found at ``checkpoint`` on ``data_root``/``split``; returns metrics.json."""
    from cov2pose.data.results import write_results_csv
    from cov2pose.engine.datamodule import check_intrinsics, first_sample_info

    data_root = Path(data_root)
    if not data_root.is_dir():
        raise FileNotFoundError(f"--data {data_root}: no such directory")
    checkpoints = find_checkpoints(checkpoint)
    metas = [read_metadata(p) for p in checkpoints]
    kinds = {m["config"]["data"]["kind"] for m in metas}
    if len(kinds) != 1:
        raise ValueError(f"{checkpoint}: checkpoints of different dataset kinds {sorted(kinds)}")
    kind = kinds.pop()
    # open every dataset before the first forward pass: a bad object or split fails at once
    datasets = []
    for path, meta in zip(checkpoints, metas, strict=True):
        dataset = _dataset_for(meta, data_root, split, None)
        info = first_sample_info(dataset)
        if kind == "bop":
            from cov2pose.data.bop import check_same_object

            check_same_object(
                data_root, int(meta["obj_id"]), (meta.get("model_info") or {}).get("diameter"), path
            )
            check_intrinsics(info["K"], f"{info['image_path']} (scene_camera.json of {data_root})")
            if meta.get("image_size") and list(info["orig_size"]) != list(meta["image_size"]):
                raise ValueError(
                    f"{info['image_path']}: images are {info['orig_size'][1]}x{info['orig_size'][0]} "
                    "(WxH) but "
                    f"{path} was trained on {meta['image_size'][1]}x{meta['image_size'][0]} images"
                )
        datasets.append(dataset)

    out_dir = Path(out_dir)
    (out_dir / "vis").mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    per_object: dict[int, dict[str, Any]] = {}
    relative_errors: dict[str, np.ndarray] = {}
    dataset_name = metas[0].get("dataset") or metas[0]["config"]["data"]["name"]
    for path, meta, dataset in zip(checkpoints, metas, datasets, strict=True):
        result = _evaluate_object(
            path, meta, dataset, data_root, out_dir / "vis", batch_size, num_vis, device, progress
        )
        rows.extend(result["rows"])
        per_object[int(meta["obj_id"])] = result["scores"]
        if "relative_errors" in result:
            relative_errors[f"obj {int(meta['obj_id'])}"] = result["relative_errors"]
    write_results_csv(out_dir / "results.csv", rows)
    metrics = {
        "dataset": dataset_name,
        "kind": kind,
        "split": split,
        "data_root": str(data_root),
        "checkpoints": {str(int(m["obj_id"])): str(p) for p, m in zip(checkpoints, metas, strict=True)},
        "mean": _mean_scores(per_object),
        "per_object": {str(k): v for k, v in sorted(per_object.items())},
    }
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    if relative_errors:
        from cov2pose.viz import plot_accuracy_curves

        plot_accuracy_curves(relative_errors, out_dir / "vis" / "accuracy_curves.png")
    (out_dir / "report.md").write_text(render_report(metrics))
    return metrics


def _mean_scores(per_object: dict[int, dict[str, Any]]) -> dict[str, float]:
    skip = ("count", "symmetric", "diameter_mm")
    first = next(iter(per_object.values()))
    keys = [
        k
        for k, v in first.items()
        if k not in skip and isinstance(v, (int, float)) and not isinstance(v, bool)
    ]
    return {k: float(np.mean([float(s[k]) for s in per_object.values()])) for k in keys}


@torch.no_grad()
def _evaluate_object(path, meta, dataset, data_root, vis_dir, batch_size, num_vis, device, progress):
    from torch.utils.data import DataLoader
    from tqdm.auto import tqdm

    from cov2pose.data.transforms import collate_samples
    from cov2pose.engine.checkpoint import load_pose_model
    from cov2pose.engine.datamodule import make_transform
    from cov2pose.pose import TranslationNormalizer

    model, _ = load_pose_model(path, map_location=device)
    normalizer = TranslationNormalizer.from_dict(meta["normalizer"])
    obj_id = int(meta["obj_id"])
    transform = make_transform(model.backbone, meta["input_size"], train=False)
    dataset.transform = _KeepOriginal(transform)
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=collate_samples)
    R_pred, t_pred, R_gt, t_gt, keys, times = [], [], [], [], [], []
    vis_at = set(
        np.linspace(0, len(dataset) - 1, num=min(num_vis, len(dataset))).round().astype(int).tolist()
    )
    vis_images: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    index = 0
    for batch in tqdm(loader, desc=f"evaluate obj {obj_id}", unit="batch", disable=not progress, leave=False):
        tic = time.perf_counter()
        out = model(batch["image"].to(device))
        elapsed = (time.perf_counter() - tic) / len(batch["R"])
        R_pred.append(out["R"].double().cpu().numpy())
        t_pred.append(normalizer.denormalize(out["t"].double().cpu().numpy()))
        R_gt.append(batch["R"].double().numpy())
        t_gt.append(batch["t"].double().numpy())
        for i in range(len(batch["R"])):
            keys.append((int(batch["scene_id"][i]), int(batch["im_id"][i])))
            times.append(elapsed)
            if index in vis_at:
                vis_images[index] = (batch["original"][i], batch["K"][i].double().numpy())
            index += 1
    R_pred, t_pred = np.concatenate(R_pred), np.concatenate(t_pred)
    R_gt, t_gt = np.concatenate(R_gt), np.concatenate(t_gt)
    rows = [
        {
            "scene_id": s,
            "im_id": i,
            "obj_id": obj_id,
            "score": 1.0,
            "R": R_pred[n],
            "t": t_pred[n],
            "time": times[n],
        }
        for n, (s, i) in enumerate(keys)
    ]
    result: dict[str, Any] = {"rows": rows}
    kind = meta["config"]["data"]["kind"]
    if kind == "bop":
        scores, relative = _bop_scores(meta, data_root, R_pred, t_pred, R_gt, t_gt)
        result["relative_errors"] = relative
    else:
        scores = _camera_scores(kind, R_pred, t_pred, R_gt, t_gt)
    scores["count"] = len(rows)
    result["scores"] = scores
    _save_vis(meta, data_root, vis_dir, vis_images, keys, R_pred, t_pred, R_gt, t_gt, scores)
    return result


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


def _bop_scores(meta, data_root, R_pred, t_pred, R_gt, t_gt) -> tuple[dict[str, Any], np.ndarray]:
    from cov2pose.data.bop import load_model_points
    from cov2pose.metrics import add_batch, adi_batch, object_scores, rotation_error_deg, translation_error

    obj_id = int(meta["obj_id"])
    info = meta.get("model_info") or {}
    points = np.asarray(load_model_points(data_root, obj_id), dtype=np.float64)
    diameter, symmetric = float(info["diameter"]), bool(info.get("symmetric", False))
    add_err = add_batch(R_pred, t_pred, R_gt, t_gt, points)
    adi_err = adi_batch(R_pred, t_pred, R_gt, t_gt, points)
    paper = object_scores(add_err, adi_err, diameter, symmetric)
    rot = np.asarray(rotation_error_deg(R_pred, R_gt))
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
        "diameter_mm": diameter,
    }
    return scores, add_s / diameter


def _camera_scores(kind, R_pred, t_pred, R_gt, t_gt) -> dict[str, Any]:
    from cov2pose.metrics import camera_pose_errors, matrix_to_quaternion, rotation_error_deg, speedplus_score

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


def _save_vis(meta, data_root, vis_dir, vis_images, keys, R_pred, t_pred, R_gt, t_gt, scores) -> None:
    from cov2pose.viz import box_corners_from_models_info, save_pose_visualisation

    box = (meta.get("model_info") or {}).get("box")
    if not box:
        return
    corners = box_corners_from_models_info(box)
    obj_id = int(meta["obj_id"])
    for n, (image, K) in vis_images.items():
        scene_id, im_id = keys[n]
        name = f"obj{obj_id:06d}_scene{scene_id:06d}_im{im_id:06d}.png"
        save_pose_visualisation(
            Path(vis_dir) / name,
            np.asarray(image),
            K,
            corners,
            R_pred[n],
            t_pred[n],
            R_gt[n],
            t_gt[n],
            label=f"obj {obj_id}",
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
            lines.append(
                f"| {obj_id} | {s['count']} "
                f"| {s['rotation_error_deg_mean']:.1f} / {s['rotation_error_deg_median']:.1f}"
                f" | {s['translation_error_mm_mean']:.1f} / {s['translation_error_mm_median']:.1f}"
                f" | {s['depth_error_mm_mean']:.1f} |"
            )
    else:
        keys = [k for k in metrics["mean"]]
        lines += ["| Object | " + " | ".join(keys) + " |", "|---|" + "---:|" * len(keys)]
        for obj_id, s in sorted(per_object.items()):
            lines.append(f"| {obj_id} | " + " | ".join(f"{float(s[k]):.3f}" for k in keys) + " |")
    lines += [
        "",
        "Pictures: `vis/` (prediction blue, ground truth green); results: `results.csv` (BOP19).",
        "",
    ]
    return "\n".join(lines)


def summarize(metrics: dict[str, Any], keys: Sequence[str] = (ADD_S_KEY,)) -> str:
    """One line per object and the mean, for the terminal."""
    parts = []
    for obj, scores in metrics["per_object"].items():
        parts.append(f"obj {obj}: " + ", ".join(f"{k} {scores[k]:.1f}" for k in keys if k in scores))
    parts.append("mean: " + ", ".join(f"{k} {metrics['mean'][k]:.1f}" for k in keys if k in metrics["mean"]))
    return "; ".join(parts)
