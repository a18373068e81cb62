"""2D detections in the BOP Challenge's format, and which ground-truth instance each one covers.

A detections file (the BOP Challenge's "default detections" for tasks 1 and 4) is a JSON list of
``{"scene_id", "image_id", "category_id", "bbox": [x, y, w, h], "score"}`` (optionally ``"time"``), the box
in pixels of the source image. A pose estimator that crops around a detector's boxes estimates, for each
target object of an image, from its ``inst_count`` highest-scoring detections of that object, as the BOP
baselines do; :func:`assign_detections` pairs those with the image's ground-truth instances (by box overlap)
only so that a cropped test set can carry the pose each crop is scored against.
"""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cov2pose.data.bop_io import BOPFormatError, Scene, load_json

ENTRY = "{scene_id, image_id, category_id, bbox: [x, y, w, h], score}"


@dataclass(frozen=True)
class Detection:
    """One detector box: ``box`` (x, y, w, h) in source pixels and its confidence ``score``."""

    box: tuple[float, float, float, float]
    score: float


def read_detections(path: str | os.PathLike) -> dict[tuple[int, int, int], list[Detection]]:
    """The detections of a BOP detections JSON by (scene_id, image_id, obj_id), best score first.

    A malformed file or entry raises an error naming the file, the entry and what was expected."""
    path = Path(path)
    content = load_json(path, f"a JSON list of {ENTRY}")
    if not isinstance(content, list):
        raise BOPFormatError(f"{path}: expected a JSON list of {ENTRY}, got {type(content).__name__}")
    by_image: dict[tuple[int, int, int], list[Detection]] = defaultdict(list)
    for index, entry in enumerate(content):
        key, detection = _parse_entry(entry, f"{path}: entry {index}")
        by_image[key].append(detection)
    return {key: sorted(found, key=lambda d: -d.score) for key, found in by_image.items()}


def _parse_entry(entry, where: str) -> tuple[tuple[int, int, int], Detection]:
    if not isinstance(entry, dict):
        raise BOPFormatError(f"{where}: expected {ENTRY}, got {type(entry).__name__}")
    ids = [entry.get(name) for name in ("scene_id", "image_id", "category_id")]
    box, score = entry.get("bbox"), entry.get("score")
    if not all(isinstance(i, int) and not isinstance(i, bool) for i in ids):
        raise BOPFormatError(f"{where}: scene_id, image_id and category_id must be integers, got {ids}")
    if not (isinstance(box, list) and len(box) == 4 and all(_finite(v) for v in box)):
        raise BOPFormatError(f"{where}: bbox must be [x, y, w, h] (four finite numbers), got {box!r}")
    if not (box[2] > 0 and box[3] > 0):
        raise BOPFormatError(f"{where}: bbox {box} has no area (expected w > 0 and h > 0)")
    if not _finite(score):
        raise BOPFormatError(f"{where}: score must be a finite number, got {score!r}")
    x, y, w, h = (float(v) for v in box)
    scene_id, im_id, obj_id = (int(i) for i in ids)  # type: ignore[arg-type]  # checked above
    return (scene_id, im_id, obj_id), Detection((x, y, w, h), float(score))  # type: ignore[arg-type]


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and bool(np.isfinite(value))


def box_iou(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """Intersection over union of (A, 4) and (B, 4) boxes (x, y, w, h) -> (A, B)."""
    import torch
    from torchvision import ops

    a, b = (torch.as_tensor(np.asarray(x, np.float64).reshape(-1, 4)) for x in (boxes_a, boxes_b))
    return ops.box_iou(ops.box_convert(a, "xywh", "xyxy"), ops.box_convert(b, "xywh", "xyxy")).numpy()


def assign_detections(
    truth_boxes: Sequence[Sequence[float]], detections: Sequence[Detection]
) -> list[Detection | None]:
    """For each of an image's ground-truth instances of one object (their boxes (x, y, w, h)), the detection
    an estimator would crop around for it, or None.

    The estimator takes the ``len(truth_boxes)`` best-scoring ``detections`` (the target's ``inst_count``);
    they are paired with the instances one to one by the largest total overlap (Hungarian, on the IoU). An
    instance left without a detection is a miss; a detection that overlaps no instance still gets one, and
    its estimate is then scored (and fails) against that instance, as the BOP evaluator would fail it."""
    from scipy.optimize import linear_sum_assignment

    kept = sorted(detections, key=lambda d: -d.score)[: len(truth_boxes)]
    if not kept:
        return [None] * len(truth_boxes)
    overlap = box_iou(np.asarray(truth_boxes, np.float64), np.array([d.box for d in kept]))
    rows, cols = linear_sum_assignment(overlap, maximize=True)
    assigned: list[Detection | None] = [None] * len(truth_boxes)
    for row, col in zip(rows, cols, strict=True):
        assigned[row] = kept[col]
    return assigned


def detections_from_poses(
    root: str | os.PathLike,
    split: str,
    estimates: Sequence[dict],
    models_dir: str | os.PathLike | None = None,
) -> list[dict]:
    """BOP detections from pose estimates: a first-stage model as the detector of a second, cropping one.

    ``estimates``: rows of a results CSV of ``root``'s ``split`` (as :func:`cov2pose.data.results.
    read_results_csv` gives them). Each becomes one entry ``{scene_id, image_id, category_id, bbox, score}``
    whose box is the 2D box of the object model's vertices projected with the estimated pose and the image's
    camera, clipped to the image (BOP's ``[x, y, w, h]``, ``w = x_max - x_min``), with the estimate's score.
    An estimate with a vertex at or behind the camera plane, or projecting wholly outside its image, gives
    no entry (its target becomes a miss). The boxes are amodal: an occluder does not shrink them, as it
    shrinks ``bbox_visib``.
    """
    from cov2pose.data.bop_io import load_model_points, load_scene

    root = Path(root)
    points: dict[int, np.ndarray] = {}
    scenes: dict[int, Scene] = {}
    entries = []
    for row in estimates:
        scene_id, im_id, obj_id = row["scene_id"], row["im_id"], row["obj_id"]
        if scene_id not in scenes:
            scenes[scene_id] = load_scene(root / split / f"{scene_id:06d}")
        if obj_id not in points:
            points[obj_id] = load_model_points(root, obj_id, models_dir)
        box = _projected_box(scenes[scene_id], im_id, points[obj_id], row["R"], row["t"])
        if box is not None:
            entries.append(
                {
                    "scene_id": scene_id,
                    "image_id": im_id,
                    "category_id": obj_id,
                    "bbox": box,
                    "score": row["score"],
                }
            )
    return entries


def _projected_box(
    scene: Scene, im_id: int, points: np.ndarray, R: np.ndarray, t: np.ndarray
) -> list[float] | None:
    """The image-clipped box [x, y, w, h] of ``points`` (P, 3) posed by (R, t) in image ``im_id``, or None."""
    from PIL import Image

    from cov2pose.render import project_points

    if im_id not in scene.cam_K:
        raise ValueError(f"{scene.scene_dir}: the estimate's image {im_id} is not in scene_camera.json")
    uv = project_points(points, scene.cam_K[im_id], R, t)  # NaN where a vertex is not in front
    if np.isnan(uv).any():
        return None
    path = scene.image_path(im_id)
    if path is None:
        raise FileNotFoundError(f"{scene.scene_dir}: no rgb/ or gray/ image {im_id:06d} to clip its box to")
    with Image.open(path) as image:
        width, height = image.size
    lo = np.maximum(uv.min(axis=0), 0.0)
    hi = np.minimum(uv.max(axis=0), [width - 1.0, height - 1.0])
    if not (hi > lo).all():
        return None
    return [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])]
