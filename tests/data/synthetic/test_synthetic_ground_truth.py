"""The written BOP ground truth against independent checks: projections, masks, boxes, depth, models."""

from __future__ import annotations

import cv2
import numpy as np
import trimesh
from scipy.spatial.distance import pdist
from synth_helpers import SMALL, iter_instances, read_gray, read_json

from cov2pose.data.synthetic import DEFAULT_OBJECTS


def model_vertices(root, obj_id: int) -> np.ndarray:
    mesh = trimesh.load(root / "models" / f"obj_{obj_id:06d}.ply", process=False)
    return np.asarray(mesh.vertices, dtype=np.float64)


def project(vertices, gt, cam) -> np.ndarray:
    K = np.array(cam["cam_K"]).reshape(3, 3)
    R = np.array(gt["cam_R_m2c"]).reshape(3, 3)
    t = np.array(gt["cam_t_m2c"])
    x = vertices @ R.T + t
    assert np.all(x[:, 2] > 0)
    uvw = x @ K.T
    return uvw[:, :2] / uvw[:, 2:]


def test_layout_and_every_image_shows_every_object_once(small_dataset):
    root = small_dataset
    for name in ("camera.json", "test_targets_bop19.json", "models/models_info.json", "dataset_info.json"):
        assert (root / name).is_file(), name
    camera = read_json(root / "camera.json")
    assert (camera["width"], camera["height"]) == (SMALL["width"], SMALL["height"])
    n_objects = len(DEFAULT_OBJECTS)
    counts = {"train_pbr": 0, "test": 0}
    for split in counts:
        scenes = sorted(p.name for p in (root / split).iterdir())
        assert scenes == [f"{i:06d}" for i in range(len(scenes))]
        for scene in scenes:
            d = root / split / scene
            gts = read_json(d / "scene_gt.json")
            assert (
                set(read_json(d / "scene_camera.json"))
                == set(gts)
                == set(read_json(d / "scene_gt_info.json"))
            )
            for im_key, entries in gts.items():
                counts[split] += 1
                assert sorted(e["obj_id"] for e in entries) == list(range(1, n_objects + 1))
                im = int(im_key)
                assert (d / "rgb" / f"{im:06d}.png").is_file() and (d / "depth" / f"{im:06d}.png").is_file()
                rgb = cv2.imread(str(d / "rgb" / f"{im:06d}.png"))
                assert rgb.shape == (SMALL["height"], SMALL["width"], 3)
                for gt_idx in range(len(entries)):
                    for sub in ("mask", "mask_visib"):
                        mask = read_gray(d / sub / f"{im:06d}_{gt_idx:06d}.png")
                        assert mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
    assert counts == {"train_pbr": SMALL["n_train"], "test": SMALL["n_test"]}
    preview = cv2.imread(str(root / "preview.png"))  # 6 training images in rows of 4
    assert preview.shape == (2 * SMALL["height"], 4 * SMALL["width"], 3)
    targets = read_json(root / "test_targets_bop19.json")
    assert {(t["scene_id"], t["im_id"]) for t in targets} <= {(0, i) for i in range(SMALL["n_test"])}
    assert all(t["inst_count"] == 1 and 1 <= t["obj_id"] <= n_objects for t in targets)


def test_projected_vertices_fall_inside_the_full_mask(small_dataset):
    root = small_dataset
    vertices = {}
    kernel = np.ones((5, 5), np.uint8)  # 2-pixel tolerance
    checked = 0
    for _, scene_dir, im_id, gt_idx, gt, _info, cam in iter_instances(root):
        obj_id = gt["obj_id"]
        if obj_id not in vertices:
            vertices[obj_id] = model_vertices(root, obj_id)
        mask = cv2.dilate(read_gray(scene_dir / "mask" / f"{im_id:06d}_{gt_idx:06d}.png"), kernel) > 0
        uv = np.round(project(vertices[obj_id], gt, cam)).astype(int)
        h, w = mask.shape
        inside_image = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        hits = np.zeros(len(uv), bool)
        hits[inside_image] = mask[uv[inside_image, 1], uv[inside_image, 0]]
        assert hits.mean() >= 0.97, (scene_dir, im_id, gt_idx, hits.mean())
        checked += 1
    assert checked == (SMALL["n_train"] + SMALL["n_test"]) * len(DEFAULT_OBJECTS)


def test_bbox_obj_agrees_with_projected_vertices_and_masks(small_dataset):
    root = small_dataset
    for _, scene_dir, im_id, gt_idx, gt, info, cam in iter_instances(root):
        uv = project(model_vertices(root, gt["obj_id"]), gt, cam)
        x, y, bw, bh = info["bbox_obj"]
        # bop_toolkit's calc_2d_bbox: (x_min, y_min, x_max - x_min, y_max - y_min) over silhouette pixels
        np.testing.assert_allclose([x, y, x + bw, y + bh], [*uv.min(axis=0), *uv.max(axis=0)], atol=2.0)
        full = read_gray(scene_dir / "mask" / f"{im_id:06d}_{gt_idx:06d}.png") > 0
        ys, xs = np.nonzero(full)
        assert [x, y, bw, bh] == [xs.min(), ys.min(), xs.max() - xs.min(), ys.max() - ys.min()]


def test_visibility_numbers_agree_with_the_two_masks_and_depth(small_dataset):
    root = small_dataset
    visib_fracts = []
    for _, scene_dir, im_id, gt_idx, gt, info, cam in iter_instances(root):
        full = read_gray(scene_dir / "mask" / f"{im_id:06d}_{gt_idx:06d}.png") > 0
        visib = read_gray(scene_dir / "mask_visib" / f"{im_id:06d}_{gt_idx:06d}.png") > 0
        depth = read_gray(scene_dir / "depth" / f"{im_id:06d}.png").astype(np.float64) * cam["depth_scale"]
        assert not np.any(visib & ~full)
        assert info["px_count_all"] == full.sum() > 0
        assert info["px_count_visib"] == visib.sum()
        assert info["px_count_valid"] == (full & (depth > 0)).sum()
        assert abs(info["visib_fract"] - visib.sum() / full.sum()) < 1e-12
        visib_fracts.append(info["visib_fract"])
        if visib.any():
            ys, xs = np.nonzero(visib)
            assert info["bbox_visib"] == [xs.min(), ys.min(), xs.max() - xs.min(), ys.max() - ys.min()]
            # visible depth lies within the object's extent around its centre's depth
            radius = np.linalg.norm(model_vertices(root, gt["obj_id"]), axis=1).max()
            z = depth[visib]
            assert np.all(z > gt["cam_t_m2c"][2] - radius - 1) and np.all(z < gt["cam_t_m2c"][2] + radius + 1)
    assert min(visib_fracts) > 0 and max(visib_fracts) == 1.0
    assert any(v < 1.0 for v in visib_fracts)  # distractors / neighbours do occlude


def test_models_info_agrees_with_the_written_plys(small_dataset):
    root = small_dataset
    info = read_json(root / "models" / "models_info.json")
    assert sorted(info, key=int) == [str(i) for i in range(1, len(DEFAULT_OBJECTS) + 1)]
    for key, entry in info.items():
        v = model_vertices(root, int(key))
        assert abs(entry["diameter"] - pdist(v).max()) < 1e-3  # brute force over all vertices
        lo, size = v.min(axis=0), np.ptp(v, axis=0)
        np.testing.assert_allclose([entry[f"min_{a}"] for a in "xyz"], lo, atol=1e-3)
        np.testing.assert_allclose([entry[f"size_{a}"] for a in "xyz"], size, atol=1e-3)
        assert 50 < entry["diameter"] < 250  # realistic object sizes in mm
        assert "symmetries_discrete" not in entry and "symmetries_continuous" not in entry


def test_plys_are_in_the_bop_toolkit_format(small_dataset):
    models = small_dataset / "models"
    duck = DEFAULT_OBJECTS.index("duck") + 1
    for obj_id in range(1, len(DEFAULT_OBJECTS) + 1):
        raw = (models / f"obj_{obj_id:06d}.ply").read_bytes()
        header = raw[: raw.index(b"end_header")].decode("ascii").splitlines()
        assert header[:2] == ["ply", "format binary_little_endian 1.0"]
        assert "property list uchar int vertex_indices" in header
        if obj_id == duck:
            assert f"comment TextureFile obj_{obj_id:06d}.png" in header
            assert {"property float texture_u", "property float texture_v"} <= set(header)
            texture = cv2.imread(str(models / f"obj_{obj_id:06d}.png"))
            assert texture is not None and texture.shape[0] >= 64
        else:
            assert {"property uchar red", "property uchar green", "property uchar blue"} <= set(header)
        mesh = trimesh.load(models / f"obj_{obj_id:06d}.ply", process=False)
        assert len(mesh.faces) > 100


def test_train_images_are_varied(small_dataset):
    # Poses cover many directions and depths; images differ from each other.
    rotations, depths = [], []
    for split, _, _, _, gt, _, _ in iter_instances(small_dataset):
        if split == "train_pbr" and gt["obj_id"] == 1:
            rotations.append(np.array(gt["cam_R_m2c"]).reshape(3, 3))
            depths.append(gt["cam_t_m2c"][2])
    angles = [
        np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)))
        for i, a in enumerate(rotations)
        for b in rotations[i + 1 :]
    ]
    assert np.median(angles) > 45
    assert max(depths) - min(depths) > 20
    for R in rotations:
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) > 0
