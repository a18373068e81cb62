"""A tiny BOP dataset written in the published format (bop_toolkit docs/bop_datasets_format.md).

The fixture returns the root and, independently of any cov2pose reader, what it wrote, so reader tests compare
against the writer's own record.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial.transform import Rotation

WIDTH, HEIGHT = 32, 24
# (split, scene_id, image extension, number of images); each image shows objects 1 and 2
SCENES = [("test", 1, ".png", 3), ("test", 2, ".png", 2), ("train_pbr", 0, ".jpg", 3)]
# visible fraction of (obj 1, obj 2) per image index: 0.05 sits below the training threshold 0.1
VISIB = [(0.9, 0.05), (0.05, 0.5), (0.3, 0.0)]


def _write_json(path: Path, content) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(content, indent=1))


def write_tiny_bop(root: Path, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    meshes = {
        1: trimesh.creation.box(extents=(40.0, 30.0, 20.0)),
        2: trimesh.creation.cylinder(radius=15.0, height=40.0, sections=16),
    }
    models_info = {}
    for obj_id, mesh in meshes.items():
        (root / "models").mkdir(parents=True, exist_ok=True)
        mesh.export(root / "models" / f"obj_{obj_id:06d}.ply", encoding="ascii")
        v = np.asarray(mesh.vertices)
        diameter = float(max(np.linalg.norm(a - b) for a in v for b in v))
        lo, size = v.min(0), v.max(0) - v.min(0)
        models_info[str(obj_id)] = {
            "diameter": diameter,
            "min_x": lo[0],
            "min_y": lo[1],
            "min_z": lo[2],
            "size_x": size[0],
            "size_y": size[1],
            "size_z": size[2],
        }
    models_info["2"]["symmetries_continuous"] = [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]
    _write_json(root / "models" / "models_info.json", models_info)
    _write_json(
        root / "camera.json",
        {
            "cx": 16.0,
            "cy": 12.0,
            "fx": 30.0,
            "fy": 31.0,
            "width": WIDTH,
            "height": HEIGHT,
            "depth_scale": 1.0,
        },
    )

    truth: dict = {"models_info": models_info, "meshes": meshes, "instances": []}
    targets = []
    for split, scene_id, ext, n_images in SCENES:
        scene = root / split / f"{scene_id:06d}"
        scene_gt, scene_cam, scene_info = {}, {}, {}
        for im_id in range(n_images):
            K = np.array([[30.0 + im_id, 0, 16.0], [0, 31.0, 12.0 + scene_id], [0, 0, 1]])
            image = rng.integers(0, 256, size=(HEIGHT, WIDTH, 3), dtype=np.uint8)
            (scene / "rgb").mkdir(parents=True, exist_ok=True)
            path = scene / "rgb" / f"{im_id:06d}{ext}"
            Image.fromarray(image).save(path, quality=95) if ext == ".jpg" else Image.fromarray(image).save(
                path
            )
            (scene / "depth").mkdir(exist_ok=True)
            Image.fromarray(rng.integers(0, 2000, size=(HEIGHT, WIDTH)).astype(np.uint16)).save(
                scene / "depth" / f"{im_id:06d}.png"
            )
            gts, infos = [], []
            for gt_id, obj_id in enumerate((1, 2)):
                R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
                t = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(400, 900)])
                visib = VISIB[im_id % len(VISIB)][gt_id]
                mask = np.zeros((HEIGHT, WIDTH), np.uint8)
                mask[2 + gt_id : 10 + im_id, 3 : 12 + gt_id] = 255
                mask_visib = mask.copy()
                mask_visib[:, :5] = 0
                for sub, m in (("mask", mask), ("mask_visib", mask_visib)):
                    (scene / sub).mkdir(exist_ok=True)
                    Image.fromarray(m).save(scene / sub / f"{im_id:06d}_{gt_id:06d}.png")
                gts.append({"cam_R_m2c": R.reshape(-1).tolist(), "cam_t_m2c": t.tolist(), "obj_id": obj_id})
                infos.append(
                    {
                        "bbox_obj": [3, 2, 9, 8],
                        "bbox_visib": [5, 2, 7, 8],
                        "px_count_all": 72,
                        "px_count_valid": 72,
                        "px_count_visib": int(72 * visib),
                        "visib_fract": visib,
                    }
                )
                truth["instances"].append(
                    {
                        "split": split,
                        "scene_id": scene_id,
                        "im_id": im_id,
                        "gt_id": gt_id,
                        "obj_id": obj_id,
                        "R": R,
                        "t": t,
                        "K": K,
                        "visib_fract": visib,
                        "image": image,
                        "path": path,
                        "mask_visib": (mask_visib > 0).astype(np.uint8),
                    }
                )
            scene_gt[str(im_id)] = gts
            scene_info[str(im_id)] = infos
            scene_cam[str(im_id)] = {"cam_K": K.reshape(-1).tolist(), "depth_scale": 1.0}
            if split == "test" and im_id != 1:
                targets += [
                    {"im_id": im_id, "inst_count": 1, "obj_id": o, "scene_id": scene_id} for o in (1, 2)
                ]
        _write_json(scene / "scene_gt.json", scene_gt)
        _write_json(scene / "scene_camera.json", scene_cam)
        _write_json(scene / "scene_gt_info.json", scene_info)
    _write_json(root / "test_targets_bop19.json", targets)
    truth["targets"] = {(t["scene_id"], t["im_id"], t["obj_id"]) for t in targets}
    return truth


@pytest.fixture
def tiny_bop(tmp_path) -> tuple[Path, dict]:
    """(root, truth) of a freshly written tiny BOP dataset named ``tiny``."""
    root = tmp_path / "tiny"
    return root, write_tiny_bop(root)


@pytest.fixture(scope="module")
def tiny_bop_template(tmp_path_factory) -> tuple[Path, dict]:
    """(root, truth) of a tiny BOP dataset written once per module: copy it before changing it."""
    root = tmp_path_factory.mktemp("template") / "tiny"
    return root, write_tiny_bop(root)
