"""The BOP Challenge's AR of one object's predictions on a BOP split (cov2pose.metrics.bop_ar does the math).

Targets: ``test_targets_bop19.json`` for a ``test*`` split of a dataset that has it; otherwise every
annotated instance of the object in every image of the split (``inst_count`` = instances per image).
Ground truth, intrinsics and depth come from the split's scene files, as the BOP toolkit reads them; the
model points and symmetries from ``models_eval/`` where it exists (as the toolkit), else ``models/``.
VSD renders the model with the project's renderer (one context per object, depth only of the needed
poses) against ``depth/`` scaled by ``depth_scale``; without depth images VSD (and so AR) is unavailable
while MSSD and MSPD are still scored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cov2pose.metrics import bop_ar

AR_KEYS = ("ar", "ar_vsd", "ar_mssd", "ar_mspd")  # percentages in metrics.json
ERRORS = ("vsd", "mssd", "mspd")
THRESHOLDS = {
    "vsd": bop_ar.VSD_SETTING_THRESHOLDS,
    "mssd": bop_ar.MSSD_THRESHOLDS,
    "mspd": bop_ar.MSPD_THRESHOLDS,
}


@dataclass
class Target:
    """One target image of an object: how many of its instances to estimate, the annotated ones, and the
    estimates made for that image (BOP's ``inst_count`` of test_targets_bop19.json)."""

    scene_id: int
    im_id: int
    inst_count: int
    gts: list  # the object's GTInstance of the image, scene_gt order
    estimates: list[int]  # indices into the predictions


@dataclass
class RecallCounts:
    """True positives per setting (C,) and targets of each error, summed over targets: what a dataset-level
    recall adds up (BOP's recall is over all targets, not a mean over objects)."""

    true_positives: dict[str, np.ndarray] = field(default_factory=dict)
    targets: int = 0

    def scores(self) -> dict[str, float]:
        """AR_* in percent; AR only with all three errors."""
        out = {
            f"ar_{name}": 100.0 * bop_ar.average_recall(tp[None], [self.targets])
            for name, tp in self.true_positives.items()
        }
        if all(f"ar_{name}" in out for name in ERRORS):
            out["ar"] = float(np.mean([out[f"ar_{name}"] for name in ERRORS]))
        return out

    def __add__(self, other: RecallCounts) -> RecallCounts:
        names = self.true_positives.keys() & other.true_positives.keys()
        tp = {n: self.true_positives[n] + other.true_positives[n] for n in names}
        return RecallCounts(tp, self.targets + other.targets)


def vsd_unavailable_reason(split_dir: Path, scene_ids) -> str | None:
    """Why VSD cannot be computed on the split (no depth/ folder in a scene), or None."""
    for scene_id in scene_ids:
        if not (split_dir / f"{scene_id:06d}" / "depth").is_dir():
            return f"{split_dir / f'{scene_id:06d}'}: no depth/ images, VSD needs the test depth"
    return None


def object_recall_counts(
    root: Path, split: str, obj_id: int, keys, R_pred, t_pred, scores, with_vsd: bool = True, split_found=None
) -> tuple[RecallCounts, str | None]:
    """Recall counts of one object's predictions (N poses, their (scene_id, im_id) keys and scores) and why
    VSD was left out (None when it was computed). ``split_found``: :func:`split_targets` of these ``keys``
    when the caller has it already."""
    from cov2pose.data.bop_io import find_models_dir, load_model_points, load_models_info

    models_dir = find_models_dir(root, prefer_eval=True)
    infos = load_models_info(root, models_dir)
    if obj_id not in infos:
        raise ValueError(f"{models_dir / 'models_info.json'}: no object {obj_id} (objects: {sorted(infos)})")
    info = infos[obj_id]
    points = load_model_points(root, obj_id, models_dir)
    sym_R, sym_t = bop_ar.symmetry_transformations(info)
    split_dir = Path(root) / split
    targets, cameras = split_found or split_targets(root, split, obj_id, keys)
    pairs = [(t, e, g) for t in targets for e in t.estimates for g in range(len(t.gts))]
    R_gt = np.array([t.gts[g].R for t, _, g in pairs]).reshape(-1, 3, 3)
    t_gt = np.array([t.gts[g].t for t, _, g in pairs]).reshape(-1, 3)
    est = np.array([e for _, e, _ in pairs], dtype=np.int64)
    K = np.array([cameras[t.scene_id]["K"][t.im_id] for t, _, _ in pairs]).reshape(-1, 3, 3)
    errors = {"mssd": np.zeros(0), "mspd": np.zeros(0)}  # no estimate of any target: every one a miss
    if pairs:
        poses, width = (R_pred[est], t_pred[est], R_gt, t_gt), _image_width(split_dir, targets)
        errors = bop_ar.normalised_point_errors(*poses, K, points, sym_R, sym_t, info["diameter"], width)
    reason = None if with_vsd else "not asked for"
    if with_vsd:
        reason = vsd_unavailable_reason(split_dir, sorted({t.scene_id for t in targets}))
    if reason is None:
        errors["vsd"] = _vsd_errors(root, models_dir, obj_id, info, pairs, cameras, R_pred, t_pred, split_dir)
    counts = _count(targets, pairs, errors, np.asarray(scores, dtype=np.float64))
    return counts, reason


def split_targets(root: Path, split: str, obj_id: int, keys) -> tuple[list[Target], dict]:
    """The object's targets in the split with their GT instances and estimates; per scene its cameras."""
    from cov2pose.data.bop_io import list_scene_ids, load_json, load_scene, load_test_targets

    by_image: dict[tuple[int, int], list[int]] = {}
    for n, (scene_id, im_id) in enumerate(keys):
        by_image.setdefault((int(scene_id), int(im_id)), []).append(n)
    split_dir = Path(root) / split
    listed = None
    if split.startswith("test") and (Path(root) / "test_targets_bop19.json").is_file():
        listed = {k: v[obj_id] for k, v in load_test_targets(root).items() if obj_id in v}
    scene_ids = sorted({s for s, _ in listed}) if listed is not None else list_scene_ids(split_dir)
    targets, cameras = [], {}
    for scene_id in scene_ids:
        scene = load_scene(split_dir / f"{scene_id:06d}", obj_id=obj_id)
        camera_path = scene.scene_dir / "scene_camera.json"
        raw = load_json(camera_path, "{im_id: {cam_K (9), depth_scale, ...}}")
        cameras[scene_id] = {
            "K": scene.cam_K,
            "depth_scale": {int(k): v.get("depth_scale") for k, v in raw.items()},
        }
        gts: dict[int, list] = {}
        for inst in scene.instances:
            gts.setdefault(inst.im_id, []).append(inst)
        images = {i for s, i in listed if s == scene_id} if listed is not None else set(gts)
        for im_id in sorted(images):
            if im_id not in scene.cam_K:
                raise ValueError(
                    f"{root}/test_targets_bop19.json: image {im_id} of scene {scene_id} is not in {split_dir}"
                )
            count = listed[(scene_id, im_id)] if listed is not None else len(gts.get(im_id, []))
            found = by_image.get((scene_id, im_id), [])
            targets.append(Target(scene_id, im_id, count, gts.get(im_id, []), found))
    return targets, cameras


def _image_width(split_dir: Path, targets: list[Target]) -> int:
    """Width of the split's images (MSPD's thresholds scale with it), read from one image's header."""
    from PIL import Image

    for t in targets:
        for sub, ext in (("rgb", "png"), ("rgb", "jpg"), ("gray", "png"), ("gray", "jpg")):
            path = split_dir / f"{t.scene_id:06d}" / sub / f"{t.im_id:06d}.{ext}"
            if path.is_file():
                with Image.open(path) as image:
                    return int(image.size[0])
    raise FileNotFoundError(
        f"{split_dir}: no rgb/ or gray/ image of a target image; MSPD needs the image width"
    )


def _read_depth(split_dir: Path, scene_id: int, im_id: int, cameras: dict) -> np.ndarray:
    """Test depth in mm: depth/IM.png times the image's depth_scale (scene_camera.json)."""
    import cv2

    path = split_dir / f"{scene_id:06d}" / "depth" / f"{im_id:06d}.png"
    scale = cameras[scene_id]["depth_scale"].get(im_id)
    if scale is None or not np.isfinite(scale) or scale <= 0:
        raise ValueError(
            f"{split_dir / f'{scene_id:06d}' / 'scene_camera.json'}: image {im_id}: expected a positive "
            f"'depth_scale' to read {path}, got {scale!r}"
        )
    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if depth is None or depth.ndim != 2:
        raise FileNotFoundError(f"{path}: missing or not a single-channel depth PNG (VSD needs it)")
    return depth.astype(np.float32) * np.float32(scale)


def _vsd_errors(root, models_dir, obj_id, info, pairs, cameras, R_pred, t_pred, split_dir) -> np.ndarray:
    """(M, taus * thresholds) VSD of the M (target, estimate, gt) pairs, settings-expanded; the model is
    rendered only where the toolkit renders it (overlapping sphere projections), one context for all."""
    from cov2pose.data.synthetic.objects import load_mesh_file
    from cov2pose.render import Instance, Renderer

    out = np.ones((len(pairs), len(bop_ar.VSD_TAUS)))
    if not pairs:
        return bop_ar.vsd_settings(out)
    est = np.array([e for _, e, _ in pairs])
    t_gt = np.array([t.gts[g].t for t, _, g in pairs])
    diameter = float(info["diameter"])
    overlap = bop_ar.sphere_projections_overlap(t_pred[est], t_gt, 0.5 * diameter)
    mesh = load_mesh_file(Path(models_dir) / f"obj_{obj_id:06d}.ply", units="mm").mesh
    renderer, test_depth, gt_depth = None, {}, {}
    try:
        for i in np.nonzero(overlap)[0]:
            target, e, g = pairs[i]
            image = (target.scene_id, target.im_id)
            if image not in test_depth:
                test_depth = {image: _read_depth(split_dir, *image, cameras)}  # targets come image by image
            depth = test_depth[image]
            if renderer is None:
                renderer = Renderer(depth.shape[1], depth.shape[0])
                renderer.add_mesh("model", mesh)
            K = cameras[target.scene_id]["K"][target.im_id]
            gt = target.gts[g]
            if (image, g) not in gt_depth:
                gt_depth = {(image, g): renderer.render([Instance("model", gt.R, gt.t)], K).depth}
            rendered = renderer.render([Instance("model", R_pred[e], t_pred[e])], K).depth
            out[i] = bop_ar.vsd_errors(rendered, gt_depth[(image, g)], depth, K, diameter)
    finally:
        if renderer is not None:
            renderer.release()
    return bop_ar.vsd_settings(out)


def _count(targets: list[Target], pairs, errors: dict, scores: np.ndarray) -> RecallCounts:
    """Match every target's estimates to its instances under each error; sum the true positives."""
    counts = RecallCounts({name: np.zeros(len(THRESHOLDS[name]), np.int64) for name in errors})
    offset = 0
    for target in targets:
        n_est, n_gt = len(target.estimates), len(target.gts)
        visib = [g.visib_fract for g in target.gts]
        found = 0
        for name, values in errors.items():
            block = values[offset : offset + n_est * n_gt].reshape(n_est, n_gt, *values.shape[1:] or (1,))
            block = np.broadcast_to(block, (n_est, n_gt, len(THRESHOLDS[name])))
            est_scores = scores[target.estimates] if n_est else np.zeros(0)
            tp, found = bop_ar.target_true_positives(
                block, THRESHOLDS[name], est_scores, visib, target.inst_count
            )
            counts.true_positives[name] += tp
        counts.targets += found
        offset += n_est * n_gt
    return counts
