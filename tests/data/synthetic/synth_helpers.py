"""Helpers for the synthetic-dataset tests: the BOP files are parsed here, independently of cov2pose."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

SMALL = dict(
    n_train=6, n_test=4, seed=3, width=160, height=120, occluders=2, images_per_scene=4, progress=False
)


def read_json(path: Path):
    with open(path) as f:
        return json.load(f)


def read_gray(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert image is not None, path
    return image


def iter_instances(root: Path):
    """(split, scene_dir, im_id, gt_idx, gt, gt_info, cam) for every annotated instance, parsed here."""
    for split in ("train_pbr", "test"):
        for scene_dir in sorted((root / split).iterdir()):
            cams = read_json(scene_dir / "scene_camera.json")
            gts = read_json(scene_dir / "scene_gt.json")
            infos = read_json(scene_dir / "scene_gt_info.json")
            for im_key, entries in gts.items():
                for gt_idx, gt in enumerate(entries):
                    yield split, scene_dir, int(im_key), gt_idx, gt, infos[im_key][gt_idx], cams[im_key]
