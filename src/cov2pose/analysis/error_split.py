"""Which part of an estimated pose fails ADD(-S): the rotation, the translation across the image or the depth?

    python -m cov2pose.analysis.error_split DATA RESULTS_CSV [--split test]

prints, per object of a BOP19 results CSV, the ADD(-S) recall (error below 10% of the diameter) of the
estimated poses and of the poses with one part of the estimate replaced by the truth: the estimated rotation
with the true translation ("rotation only"), the true rotation with the estimated translation ("translation
only"), and the translation split into its image-plane (x, y) and depth (z) parts. A part whose "only"
recall is near 100% is not what limits the estimate; the part whose recall is nearest the estimate's is.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cov2pose.data.bop_io import (
    find_models_dir,
    list_scene_ids,
    load_model_points,
    load_models_info,
    load_scene,
)
from cov2pose.data.bop_objects import symmetric_ids_from_models_info
from cov2pose.data.results import read_results_csv
from cov2pose.metrics.pose_errors import accuracy_percent, add_s_correct_batch

PARTS = ("estimate", "rotation only", "translation only", "x, y only", "depth only")


def recall_by_pose_part(
    R_est, t_est, R_gt, t_gt, points, diameter: float, symmetric: bool
) -> dict[str, float]:
    """ADD(-S) recall (%) of N estimates and of their one-part variants.

    R_est, R_gt: (N, 3, 3); t_est, t_gt: (N, 3) in the units of ``points`` (P, 3) and ``diameter``.
    Returns a percentage for each name of :data:`PARTS`."""
    R_est, t_est, R_gt, t_gt = (np.asarray(a, dtype=np.float64) for a in (R_est, t_est, R_gt, t_gt))
    t_xy = np.concatenate([t_est[:, :2], t_gt[:, 2:]], axis=1)
    t_z = np.concatenate([t_gt[:, :2], t_est[:, 2:]], axis=1)
    variants = dict(
        zip(PARTS, ((R_est, t_est), (R_est, t_gt), (R_gt, t_est), (R_gt, t_xy), (R_gt, t_z)), strict=True)
    )
    return {
        name: accuracy_percent(add_s_correct_batch(R, t, R_gt, t_gt, points, diameter, symmetric))
        for name, (R, t) in variants.items()
    }


def matched_poses(
    root: Path, split: str, rows: list[dict], obj_id: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(R_est, t_est, R_gt, t_gt) of one object's results rows that have a ground-truth instance in their
    image (one instance per object and image, as the benchmark and LM-O have)."""
    truth = {}
    for scene_id in list_scene_ids(root / split):
        for inst in load_scene(root / split / f"{scene_id:06d}", obj_id).instances:
            truth[(scene_id, inst.im_id)] = (inst.R, inst.t)
    rows = [r for r in rows if r["obj_id"] == obj_id and (r["scene_id"], r["im_id"]) in truth]
    if not rows:
        raise ValueError(f"object {obj_id}: no results row matches a ground-truth instance of {root / split}")
    gt = [truth[(r["scene_id"], r["im_id"])] for r in rows]
    R_est, t_est = np.stack([r["R"] for r in rows]), np.stack([r["t"] for r in rows])
    return R_est, t_est, np.stack([g[0] for g in gt]), np.stack([g[1] for g in gt])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path, help="the BOP dataset's root (models/, the split's scenes)")
    parser.add_argument("results", type=Path, help="a BOP19 results CSV of that split")
    parser.add_argument("--split", default="test")
    args = parser.parse_args(argv)
    infos = load_models_info(args.data, find_models_dir(args.data, prefer_eval=True))
    symmetric = symmetric_ids_from_models_info(infos)
    rows = read_results_csv(args.results)
    table = {}
    for obj_id in sorted({r["obj_id"] for r in rows}):
        poses = matched_poses(args.data, args.split, rows, obj_id)
        points = load_model_points(args.data, obj_id)
        recalls = recall_by_pose_part(*poses, points, float(infos[obj_id]["diameter"]), obj_id in symmetric)
        table[obj_id] = {"count": len(poses[0]), **{k: round(v, 1) for k, v in recalls.items()}}
    print(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
