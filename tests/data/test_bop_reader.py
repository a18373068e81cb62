from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from cov2pose.data.base import ImageReadError
from cov2pose.data.bop import (
    BOPFormatError,
    BOPObjectDataset,
    load_model_points,
    load_models_info,
    load_scene,
    load_test_targets,
    paper_splits,
    train_val_indices,
    train_val_split,
)
from cov2pose.data.transforms import PoseTransform, collate_samples


def _expected(truth, split, obj_id, min_visib):
    return [
        i
        for i in truth["instances"]
        if i["split"] == split and i["obj_id"] == obj_id and i["visib_fract"] >= min_visib
    ]


def test_test_split_yields_every_instance_of_the_object_as_written(tiny_bop):
    root, truth = tiny_bop
    ds = BOPObjectDataset(root, "test", obj_id=2)
    expected = _expected(truth, "test", 2, 0.0)  # test default: no visibility threshold
    assert len(ds) == len(expected) == 5
    for k, exp in enumerate(expected):
        s = ds[k]
        assert (s["scene_id"], s["im_id"], s["obj_id"], s["gt_id"]) == (exp["scene_id"], exp["im_id"], 2, 1)
        np.testing.assert_allclose(s["R"], exp["R"], atol=1e-6)
        np.testing.assert_allclose(s["t"], exp["t"], rtol=1e-6)
        np.testing.assert_array_equal(s["K"], exp["K"].astype(np.float32))
        assert s["R"].dtype == s["t"].dtype == s["K"].dtype == np.float32
        assert s["R"].shape == (3, 3) and s["t"].shape == (3,)
        np.testing.assert_array_equal(s["image"], exp["image"])  # png: lossless
        np.testing.assert_array_equal(s["mask"], exp["mask_visib"])
        assert s["orig_size"] == (24, 32) and s["image_path"] == str(exp["path"])


def test_training_split_drops_instances_below_visibility_threshold_and_reads_jpg(tiny_bop):
    import cv2

    root, truth = tiny_bop
    ds = BOPObjectDataset(root, "train_pbr", obj_id=1)
    expected = _expected(truth, "train_pbr", 1, 0.1)
    assert ds.min_visib_fract == {"train_pbr": 0.1}
    assert [k[1] for k in ds.keys()] == [e["im_id"] for e in expected] == [0, 2]
    for k, exp in enumerate(expected):
        independent = cv2.cvtColor(cv2.imread(str(exp["path"])), cv2.COLOR_BGR2RGB)
        assert np.abs(ds[k]["image"].astype(int) - independent.astype(int)).max() <= 2
    assert len(BOPObjectDataset(root, "train_pbr", obj_id=1, min_visib_fract=0.0)) == 3


def test_targets_only_and_image_list_restrict_the_samples(tiny_bop):
    root, truth = tiny_bop
    ds = BOPObjectDataset(root, "test", obj_id=1, targets_only=True)
    keys = {(s, i, 1) for s, i, _ in ds.keys()}
    expected = {k for k in truth["targets"] if k[2] == 1}
    assert keys == expected and len(keys) == 3
    ds = BOPObjectDataset(root, "test", obj_id=1, images=[(2, 1)])
    assert ds.keys() == [(2, 1, 0)]


def test_several_splits_concatenate_and_poses_need_no_images(tiny_bop):
    root, truth = tiny_bop
    ds = BOPObjectDataset(root, ("test", "train_pbr"), obj_id=1, min_visib_fract=0.0)
    expected = [i for i in truth["instances"] if i["obj_id"] == 1]
    R, t = ds.poses()
    np.testing.assert_allclose(R, np.stack([e["R"] for e in expected]), atol=1e-12)
    np.testing.assert_allclose(t, np.stack([e["t"] for e in expected]), atol=1e-9)


def test_transform_and_collate_give_batched_tensors(tiny_bop):
    root, _ = tiny_bop
    ds = BOPObjectDataset(root, "test", obj_id=1, transform=PoseTransform((16, 20)))
    batch = collate_samples([ds[0], ds[1]])
    assert batch["image"].shape == (2, 3, 16, 20) and batch["image"].dtype == torch.float32
    assert batch["R"].shape == (2, 3, 3) and batch["t"].shape == (2, 3) and batch["K"].shape == (2, 3, 3)
    assert batch["obj_id"].tolist() == [1, 1] and isinstance(batch["mask"], list)
    assert batch["orig_size"] == [(24, 32), (24, 32)]


def test_train_val_split_is_seeded_disjoint_and_ten_percent():
    tr, va = train_val_indices(50, 0.1, seed=3)
    assert len(va) == 5 and len(tr) == 45 and set(tr) | set(va) == set(range(50)) and not set(tr) & set(va)
    tr2, va2 = train_val_indices(50, 0.1, seed=3)
    np.testing.assert_array_equal(va, va2)
    assert not np.array_equal(va, train_val_indices(50, 0.1, seed=4)[1])
    with pytest.raises(ValueError, match="val_fraction"):
        train_val_indices(50, 1.0)


def test_train_val_split_on_a_dataset(tiny_bop):
    root, _ = tiny_bop
    ds = BOPObjectDataset(root, "test", obj_id=2)
    train, val = train_val_split(ds, 0.2, seed=0)
    assert len(train) + len(val) == len(ds) and len(val) == 1
    assert val[0]["image_path"] not in {train[i]["image_path"] for i in range(len(train))}


def test_models_info_points_and_targets(tiny_bop):
    root, truth = tiny_bop
    info = load_models_info(root)
    assert set(info) == {1, 2}
    assert info[1]["diameter"] == pytest.approx(np.linalg.norm([40, 30, 20]))
    for obj_id, mesh in truth["meshes"].items():
        pts = load_model_points(root, obj_id)
        assert pts.shape == mesh.vertices.shape
        np.testing.assert_allclose(np.sort(pts, axis=0), np.sort(mesh.vertices, axis=0), atol=1e-5)
    targets = load_test_targets(root)
    assert {(s, i, o) for (s, i), objs in targets.items() for o in objs} == truth["targets"]


def test_paper_splits():
    assert paper_splits("lmo").train == ("train_pbr",)
    assert paper_splits("YCB-V").train == ("train_real", "train_pbr")
    assert paper_splits("lm").test == "test"
    with pytest.raises(ValueError, match="tless"):
        paper_splits("tless")


# ------------------------------------------------------------------ error paths


def test_missing_annotation_file_names_the_path(tiny_bop):
    root, _ = tiny_bop
    path = root / "test" / "000002" / "scene_gt_info.json"
    path.unlink()
    with pytest.raises(FileNotFoundError, match="scene_gt_info.json") as exc:
        BOPObjectDataset(root, "test", obj_id=1)
    assert str(path) in str(exc.value) and "visib_fract" in str(exc.value)


def test_missing_key_names_file_image_and_key(tiny_bop):
    root, _ = tiny_bop
    path = root / "test" / "000001" / "scene_gt.json"
    gt = json.loads(path.read_text())
    del gt["2"][0]["cam_t_m2c"]  # object 1's annotation
    del gt["1"][1]["cam_R_m2c"]  # object 2's annotation
    path.write_text(json.dumps(gt))
    with pytest.raises(
        BOPFormatError, match=r"scene 1, image 2, instance 0 \(gt index\): missing key 'cam_t_m2c'"
    ) as exc:
        BOPObjectDataset(root, "test", obj_id=1)
    assert str(path) in str(exc.value)
    with pytest.raises(BOPFormatError, match=r"image 1, instance 1 \(gt index\): missing key 'cam_R_m2c'"):
        load_scene(path.parent)  # without an object filter every annotation is parsed


def test_mismatched_image_ids_name_both_files(tiny_bop):
    root, _ = tiny_bop
    scene = root / "test" / "000001"
    cam = json.loads((scene / "scene_camera.json").read_text())
    cam["7"] = cam.pop("2")
    (scene / "scene_camera.json").write_text(json.dumps(cam))
    with pytest.raises(BOPFormatError) as exc:
        BOPObjectDataset(root, "test", obj_id=1)
    msg = str(exc.value)
    assert str(scene / "scene_gt.json") in msg and str(scene / "scene_camera.json") in msg
    assert "[2]" in msg and "[7]" in msg


def test_mismatched_annotation_counts_name_both_files(tiny_bop):
    root, _ = tiny_bop
    scene = root / "test" / "000002"
    info = json.loads((scene / "scene_gt_info.json").read_text())
    info["0"].pop()
    (scene / "scene_gt_info.json").write_text(json.dumps(info))
    with pytest.raises(BOPFormatError, match="image 0 has 2 annotations in the first and 1") as exc:
        BOPObjectDataset(root, "test", obj_id=2)
    assert str(scene / "scene_gt.json") in str(exc.value) and str(scene / "scene_gt_info.json") in str(
        exc.value
    )


def test_unreadable_image_raises_or_is_skipped_and_counted(tiny_bop):
    root, _ = tiny_bop
    bad = root / "test" / "000001" / "rgb" / "000000.png"
    bad.write_bytes(b"not a png at all")
    ds = BOPObjectDataset(root, "test", obj_id=1)  # lazy: building reads no pixels
    with pytest.raises(ImageReadError, match="000000.png"):
        ds[0]
    ds = BOPObjectDataset(root, "test", obj_id=1, skip_bad=True)
    assert ds.num_skipped == 1 and ds.skipped_paths == [str(bad)]
    assert len(ds) == 4 and all(ds[i]["image_path"] != str(bad) for i in range(len(ds)))


def test_image_corrupted_after_construction_is_replaced_when_skipping(tiny_bop):
    root, _ = tiny_bop
    ds = BOPObjectDataset(root, "test", obj_id=1, skip_bad=True)
    first = ds[0]["image_path"]
    with open(first, "rb") as f:
        head = f.read(80)
    with open(first, "wb") as f:  # truncated: the header still opens, decoding fails
        f.write(head)
    sample = ds[0]
    assert sample["image_path"] != first and ds.skipped_paths == [first]


def test_missing_image_raises_with_path_or_is_skipped(tiny_bop):
    root, _ = tiny_bop
    missing = root / "test" / "000002" / "rgb" / "000001.png"
    missing.unlink()
    with pytest.raises(FileNotFoundError, match="000001.png"):
        BOPObjectDataset(root, "test", obj_id=2)
    ds = BOPObjectDataset(root, "test", obj_id=2, skip_bad=True)
    assert ds.num_skipped == 1 and len(ds) == 4


def test_absent_object_and_bad_models_info_are_clear_errors(tiny_bop):
    root, _ = tiny_bop
    with pytest.raises(ValueError, match="object 9"):
        BOPObjectDataset(root, "test", obj_id=9)
    with pytest.raises(FileNotFoundError, match="val"):
        BOPObjectDataset(root, "val", obj_id=1)
    path = root / "models" / "models_info.json"
    info = json.loads(path.read_text())
    del info["2"]["diameter"]
    path.write_text(json.dumps(info))
    with pytest.raises(BOPFormatError, match="object 2: expected a positive number 'diameter'"):
        load_models_info(root)
    with pytest.raises(FileNotFoundError, match="obj_000005.ply"):
        load_model_points(root, 5)
