"""A contact sheet of a written BOP split: images with each instance's visible outline and 3D box drawn
from the files alone (poses, K, models_info), so a wrong pose or mask shows at a glance."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from cov2pose.render import project_points
from cov2pose.viz import box_corners_from_models_info, draw_box

_COLORS = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48), (145, 30, 180)]


def _imread(path: Path, flags: int) -> np.ndarray:
    image = cv2.imread(str(path), flags)
    if image is None:
        raise FileNotFoundError(f"{path}: missing or not an image")
    return image


def write_preview(root, path=None, split: str = "train_pbr", count: int = 8, columns: int = 4) -> Path:
    """Draw the first ``count`` images of ``split`` in a grid; return the PNG path (root/preview.png)."""
    root = Path(root)
    path = Path(path) if path is not None else root / "preview.png"
    models_info = json.loads((root / "models" / "models_info.json").read_text())
    tiles = []
    for scene_dir in sorted(p for p in (root / split).iterdir() if p.is_dir() and not p.name.startswith(".")):
        gts = json.loads((scene_dir / "scene_gt.json").read_text())
        cams = json.loads((scene_dir / "scene_camera.json").read_text())
        for im_key in sorted(gts, key=int):
            rgb_path = next((scene_dir / "rgb").glob(f"{int(im_key):06d}.*"))
            image = _imread(rgb_path, cv2.IMREAD_COLOR)
            K = np.array(cams[im_key]["cam_K"]).reshape(3, 3)
            for gt_idx, gt in enumerate(gts[im_key]):
                color = _COLORS[(gt["obj_id"] - 1) % len(_COLORS)][::-1]
                mask = _imread(scene_dir / "mask_visib" / f"{int(im_key):06d}_{gt_idx:06d}.png", 0)
                contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
                cv2.drawContours(image, contours, -1, color, 1)
                R, t = np.array(gt["cam_R_m2c"]).reshape(3, 3), np.array(gt["cam_t_m2c"])
                uv = project_points(box_corners_from_models_info(models_info[str(gt["obj_id"])]), K, R, t)
                draw_box(image, uv, color, thickness=1)
                centre = np.round(uv.mean(axis=0)).astype(int)
                cv2.putText(image, str(gt["obj_id"]), tuple(map(int, centre)), 0, 0.5, color, 1, cv2.LINE_AA)
            tiles.append(image)
            if len(tiles) == count:
                break
        if len(tiles) == count:
            break
    if not tiles:
        raise ValueError(f"no images in {root / split}")
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // columns)
    sheet = np.zeros((rows * h, min(columns, len(tiles)) * w, 3), np.uint8)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * h : (r + 1) * h, c * w : (c + 1) * w] = tile
    if not cv2.imwrite(str(path), sheet):
        raise OSError(f"could not write {path}")
    return path
