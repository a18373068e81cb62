"""Ground truth, cameras and image sizes are checked for every sample, a bad one named (issue 11: 4, 5).

The truth a check is held to is independent of the readers: scipy's rotations, the tiny dataset's own
record of what it wrote, and numbers chosen here.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from cov2pose.data.base import ImageSizeError
from cov2pose.data.bop import BOPFormatError, BOPObjectDataset, load_model_points, load_models_info
from cov2pose.data.checks import intrinsics_problem, rotation_problem, translation_problem

SCENE = ("test", 1)  # scene 000001 of the tiny dataset: images 0..2, objects 1 (gt 0) and 2 (gt 1)


def _edit_gt(root, im_id, gt_id, key, value):
    path = root / SCENE[0] / f"{SCENE[1]:06d}" / "scene_gt.json"
    gt = json.loads(path.read_text())
    gt[str(im_id)][gt_id][key] = value
    path.write_text(json.dumps(gt))
    return path


R_GOOD = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
BAD_ROTATIONS = {
    "scaled": 1.1 * R_GOOD,
    "rank-1": np.outer([1.0, 0, 0], [1.0, 0, 0]),
    "zero": np.zeros((3, 3)),
    "reflection": R_GOOD @ np.diag([1.0, 1.0, -1.0]),
    "sheared": R_GOOD + np.array([[0, 0.01, 0], [0, 0, 0], [0, 0, 0]]),
}


@pytest.mark.parametrize("kind", sorted(BAD_ROTATIONS))
def test_a_rotation_that_is_none_is_refused_naming_file_scene_image_and_instance(tiny_bop, kind):
    root, _ = tiny_bop
    path = _edit_gt(root, 2, 0, "cam_R_m2c", BAD_ROTATIONS[kind].reshape(-1).tolist())
    with pytest.raises(
        BOPFormatError, match=r"scene 1, image 2, instance 0 \(gt index\): 'cam_R_m2c'"
    ) as exc:
        BOPObjectDataset(root, "test", obj_id=1)
    assert str(path) in str(exc.value) and "not a rotation" in str(exc.value)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("t_z", [0.0, -350.0])
def test_an_object_behind_the_camera_is_refused(tiny_bop, t_z):
    root, _ = tiny_bop
    path = _edit_gt(root, 1, 1, "cam_t_m2c", [10.0, -5.0, t_z])
    with pytest.raises(
        BOPFormatError, match=r"scene 1, image 1, instance 1 \(gt index\): 'cam_t_m2c'"
    ) as exc:
        BOPObjectDataset(root, "test", obj_id=2)
    assert str(path) in str(exc.value) and "t_z" in str(exc.value)


def test_a_rotation_rounded_as_bop_files_store_it_loads(tiny_bop):
    root, _ = tiny_bop
    rounded = np.round(R_GOOD, 6)  # BOP's files carry 6 to 17 significant digits
    _edit_gt(root, 2, 0, "cam_R_m2c", rounded.reshape(-1).tolist())
    ds = BOPObjectDataset(root, "test", obj_id=1)
    np.testing.assert_allclose(ds.poses()[0][ds.keys().index((1, 2, 0))], rounded)


@pytest.mark.parametrize(
    "K, what",
    [
        (np.zeros((3, 3)), "focal lengths"),
        (np.array([[500.0, 0, 16], [0, -500.0, 12], [0, 0, 1]]), "focal lengths"),
        (np.array([[500.0, 0, 16], [0, 500.0, 12], [0, 0, 0]]), "last rows"),
        (np.array([[500.0, 0, 16], [3.0, 500.0, 12], [0, 0, 1]]), "last rows"),
    ],
)
def test_an_invalid_camera_of_any_image_is_refused_naming_it(tiny_bop, K, what):
    root, _ = tiny_bop
    path = root / "test" / "000002" / "scene_camera.json"
    cameras = json.loads(path.read_text())
    cameras["1"]["cam_K"] = K.reshape(-1).tolist()  # the last image: the first one stays valid
    path.write_text(json.dumps(cameras))
    with pytest.raises(BOPFormatError, match=rf"scene 2, image 1: 'cam_K' = .*{what}") as exc:
        BOPObjectDataset(root, "test", obj_id=1)
    assert str(path) in str(exc.value)


def test_a_later_image_of_another_size_is_refused_naming_it(tiny_bop):
    root, truth = tiny_bop
    later = [i for i in truth["instances"] if i["split"] == "test" and i["obj_id"] == 1][-1]["path"]
    Image.fromarray(np.zeros((48, 64, 3), np.uint8)).save(later)
    ds = BOPObjectDataset(root, "test", obj_id=1)
    assert ds.image_size == (24, 32)  # the first image's, from its header
    ds[0]  # the first samples read as before
    with pytest.raises(
        ImageSizeError, match=r"image is 64x48 \(WxH\) but this dataset's images are 32x24"
    ) as e:
        ds[len(ds) - 1]
    assert str(later) in str(e.value)
    skipping = BOPObjectDataset(root, "test", obj_id=1, skip_bad=True)
    with pytest.raises(ImageSizeError):  # a readable image of the wrong size is an error, not a skip
        skipping[len(skipping) - 1]


def test_a_mask_of_another_size_than_its_image_is_refused(tiny_bop):
    root, _ = tiny_bop
    mask = root / "test" / "000001" / "mask_visib" / "000000_000000.png"
    Image.fromarray(np.zeros((10, 10), np.uint8)).save(mask)
    with pytest.raises(ImageSizeError, match=r"mask is 10x10 \(WxH\) but its image .* is 32x24") as exc:
        BOPObjectDataset(root, "test", obj_id=1)[0]
    assert str(mask) in str(exc.value)


def test_out_of_range_visible_fraction_and_non_finite_vertices_are_refused(tiny_bop):
    root, _ = tiny_bop
    info_path = root / "test" / "000001" / "scene_gt_info.json"
    info = json.loads(info_path.read_text())
    info["0"][0]["visib_fract"] = 1.5
    info_path.write_text(json.dumps(info))
    with pytest.raises(BOPFormatError, match=r"'visib_fract' = 1.5; expected a value in \[0, 1\]"):
        BOPObjectDataset(root, "test", obj_id=1)
    ply = root / "models" / "obj_000001.ply"
    lines = ply.read_text().splitlines()
    first_vertex = lines.index("end_header") + 1
    lines[first_vertex] = "nan 0 0"
    ply.write_text("\n".join(lines) + "\n")
    with pytest.raises(BOPFormatError, match="1 of 8 vertices have non-finite coordinates") as exc:
        load_model_points(root, 1)
    assert str(ply) in str(exc.value)


@pytest.mark.parametrize("key, value", [("size_x", "wide"), ("min_y", None), ("symmetries_discrete", 3)])
def test_models_info_box_and_symmetries_must_have_their_types(tiny_bop, key, value):
    root, _ = tiny_bop
    path = root / "models" / "models_info.json"
    info = json.loads(path.read_text())
    info["2"][key] = value
    path.write_text(json.dumps(info))
    with pytest.raises(BOPFormatError, match=rf"object 2: expected .*'{key}'") as exc:
        load_models_info(root)
    assert str(path) in str(exc.value)


def test_the_checks_against_independent_truth():
    for R in Rotation.random(20, random_state=3).as_matrix():
        assert rotation_problem(R) is None
    assert rotation_problem(np.eye(3) + 2e-3) is not None
    assert rotation_problem(-np.eye(3)) is not None  # det -1
    assert translation_problem(np.array([0.0, 0.0, 1e-3])) is None
    assert "t_z" in translation_problem(np.array([0.0, 0.0, -1e-3]))
    assert intrinsics_problem(np.array([[572.4, 0, 325.3], [0, 573.6, 242.0], [0, 0, 1]])) is None  # LM's K
    assert intrinsics_problem(np.full((3, 3), np.nan)) == "non-finite entries"
