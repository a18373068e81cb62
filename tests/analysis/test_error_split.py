"""`cov2pose.analysis.error_split`: recalls with one part of the estimate replaced by the truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from cov2pose.analysis.error_split import PARTS, main, recall_by_pose_part
from cov2pose.data.results import write_results_csv

DIAMETER = 100.0  # a 10 mm threshold


def _cases():
    """Five ground-truth poses and estimates that each get one part wrong by a known amount.

    A pure translation offset moves every point by exactly |offset| (ADD = |offset|): 20 mm fails, 5 mm
    passes. A half turn about z moves the points of a cloud spread over +-50 mm by far more than 10 mm."""
    rng = np.random.default_rng(0)
    R_gt = Rotation.random(5, random_state=1).as_matrix()
    t_gt = np.column_stack([rng.uniform(-50, 50, 5), rng.uniform(-50, 50, 5), rng.uniform(500, 900, 5)])
    R_est, t_est = R_gt.copy(), t_gt.copy()
    t_est[1, 2] += 20.0  # depth wrong
    t_est[2, 0] += 20.0  # image plane wrong
    R_est[3] = R_gt[3] @ Rotation.from_euler("z", 180, degrees=True).as_matrix()  # rotation wrong
    t_est[4] += [3.0, 0.0, 4.0]  # 5 mm off: still correct
    return R_est, t_est, R_gt, t_gt


def _cloud():
    return np.random.default_rng(2).uniform(-50, 50, size=(400, 3))


def _sparse_cloud_symmetric_about_z():
    """Four points 40 mm from the centre, mapped onto each other by a half turn about z; the nearest point to
    any of them moved by an offset of at most 20 mm is itself, so ADD-S of a translation offset is |offset|
    here too (in a dense cloud it would be far less)."""
    return np.array([[40.0, 0, 0], [-40.0, 0, 0], [0, 40.0, 0], [0, -40.0, 0]])


def test_each_part_fails_only_where_it_was_made_wrong():
    recalls = recall_by_pose_part(*_cases(), _cloud(), DIAMETER, symmetric=False)
    assert list(recalls) == list(PARTS)
    # passing estimates: of 0 and 4 (estimate); of all but 3 (rotation only); 0, 3, 4 (translation); ...
    expected = {
        "estimate": 40,
        "rotation only": 80,
        "translation only": 60,
        "x, y only": 80,
        "depth only": 80,
    }
    assert recalls == pytest.approx(expected)


def test_a_symmetric_objects_rotation_is_scored_up_to_its_symmetry():
    recalls = recall_by_pose_part(*_cases(), _sparse_cloud_symmetric_about_z(), DIAMETER, symmetric=True)
    assert recalls["rotation only"] == pytest.approx(100.0)
    assert recalls["estimate"] == pytest.approx(60.0)


def _write_dataset(root, R_gt, t_gt):
    (root / "models").mkdir(parents=True)
    trimesh.creation.box(extents=(60.0, 60.0, 60.0)).export(root / "models" / "obj_000001.ply")
    info = {"1": {"diameter": DIAMETER, "min_x": -30, "min_y": -30, "min_z": -30}}
    (root / "models" / "models_info.json").write_text(json.dumps(info))
    scene = root / "test" / "000000"
    scene.mkdir(parents=True)
    K = [500.0, 0, 320, 0, 500.0, 240, 0, 0, 1]
    gt = {
        str(i): [{"obj_id": 1, "cam_R_m2c": R.ravel().tolist(), "cam_t_m2c": t.tolist()}]
        for i, (R, t) in enumerate(zip(R_gt, t_gt, strict=True))
    }
    (scene / "scene_gt.json").write_text(json.dumps(gt))
    (scene / "scene_camera.json").write_text(json.dumps({i: {"cam_K": K, "depth_scale": 1.0} for i in gt}))
    (scene / "scene_gt_info.json").write_text(json.dumps({i: [{"visib_fract": 1.0}] for i in gt}))


def test_the_command_matches_results_rows_to_their_images(tmp_path, capsys):
    R_est, t_est, R_gt, t_gt = _cases()
    _write_dataset(tmp_path / "data", R_gt, t_gt)
    rows = [
        {"scene_id": 0, "im_id": i, "obj_id": 1, "score": 1.0, "R": R, "t": t, "time": -1}
        for i, (R, t) in reversed(list(enumerate(zip(R_est, t_est, strict=True))))  # any order
    ]
    write_results_csv(tmp_path / "results.csv", rows)
    assert main([str(tmp_path / "data"), str(tmp_path / "results.csv")]) == 0
    table = json.loads(capsys.readouterr().out)
    assert table["1"]["count"] == 5
    # the box's vertices (+-30 mm): a half turn about z maps the cube onto itself point for point, but ADD
    # pairs each vertex with its own image, 2 * 30 * sqrt(2) mm away
    assert table["1"]["rotation only"] == pytest.approx(80.0)
    assert table["1"]["estimate"] == pytest.approx(40.0)


def test_results_for_images_without_that_object_are_refused(tmp_path):
    R_est, t_est, R_gt, t_gt = _cases()
    _write_dataset(tmp_path / "data", R_gt, t_gt)
    rows = [{"scene_id": 0, "im_id": 9, "obj_id": 1, "score": 1.0, "R": R_est[0], "t": t_est[0], "time": -1}]
    write_results_csv(tmp_path / "results.csv", rows)
    with pytest.raises(ValueError, match="object 1: no results row matches"):
        main([str(tmp_path / "data"), str(tmp_path / "results.csv")])
