"""BOP detections files: reading (best score first, malformed entries refused by file and entry), box IoU
against a hand-computed overlap, and the pairing of an image's detections with its instances."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cov2pose.data.bop_io import BOPFormatError
from cov2pose.data.detections import Detection, assign_detections, box_iou, read_detections


def _entry(scene, image, obj, box, score):
    return {
        "scene_id": scene,
        "image_id": image,
        "category_id": obj,
        "bbox": box,
        "score": score,
        "time": 0.1,
    }


def test_detections_are_grouped_by_image_and_object_best_score_first(tmp_path):
    path = tmp_path / "det.json"
    entries = [
        _entry(0, 3, 1, [10, 20, 30, 40], 0.2),
        _entry(0, 3, 1, [12, 22, 30, 40], 0.9),
        _entry(0, 3, 2, [50, 60, 10, 10], 0.5),
        _entry(1, 3, 1, [1, 2, 3, 4], 0.7),
    ]
    path.write_text(json.dumps(entries))
    found = read_detections(path)
    assert set(found) == {(0, 3, 1), (0, 3, 2), (1, 3, 1)}
    assert [d.score for d in found[(0, 3, 1)]] == [0.9, 0.2]
    assert found[(0, 3, 1)][0].box == (12.0, 22.0, 30.0, 40.0)


@pytest.mark.parametrize(
    "content, message",
    [
        ({"not": "a list"}, "expected a JSON list"),
        ([[1, 2]], "entry 0: expected {scene_id"),
        ([_entry(0, 1, 1, [1, 2, 3], 0.5)], r"entry 0: bbox must be \[x, y, w, h\]"),
        (
            [_entry(0, 1, 1, [1, 2, 3, 4], 0.5), _entry(0, 1, 1, [1, 2, 0, 4], 0.5)],
            "entry 1: bbox .* no area",
        ),
        ([_entry(0, 1.5, 1, [1, 2, 3, 4], 0.5)], "entry 0: scene_id, image_id and category_id must be integ"),
        ([_entry(0, 1, 1, [1, 2, 3, 4], None)], "entry 0: score must be a finite number"),
        ([_entry(0, 1, 1, [1, 2, float("nan"), 4], 0.5)], "entry 0: bbox must be"),
    ],
)
def test_malformed_files_are_refused_naming_the_file_and_entry(tmp_path, content, message):
    path = tmp_path / "det.json"
    path.write_text(json.dumps(content))
    with pytest.raises(BOPFormatError, match=message) as caught:
        read_detections(path)
    assert str(path) in str(caught.value)


def test_box_iou_is_the_hand_computed_overlap():
    # [0, 10] x [0, 10] and [5, 15] x [0, 10]: intersection 50, union 150
    iou = box_iou(np.array([[0.0, 0.0, 10.0, 10.0]]), np.array([[5.0, 0.0, 10.0, 10.0], [20, 20, 1, 1]]))
    np.testing.assert_allclose(iou, [[1.0 / 3.0, 0.0]])


def test_the_best_scored_detections_pair_with_the_instances_they_overlap():
    truth = [[0.0, 0.0, 10.0, 10.0], [100.0, 100.0, 10.0, 10.0]]
    near_second, near_first = Detection((101.0, 99.0, 10.0, 10.0), 0.9), Detection((1.0, 1.0, 9.0, 9.0), 0.8)
    weak = Detection((0.0, 0.0, 10.0, 10.0), 0.1)  # a perfect box, but only two instances are asked for
    assert assign_detections(truth, [weak, near_first, near_second]) == [near_first, near_second]
    assert assign_detections(truth, [near_second]) == [None, near_second]  # the first instance is missed
    assert assign_detections(truth, []) == [None, None]
    # one instance, two detections: the better score is the estimator's, even if it overlaps less
    assert assign_detections(truth[:1], [weak, near_first]) == [near_first]


def _estimate(inst, R=None, t=None):
    return {
        "scene_id": inst["scene_id"],
        "im_id": inst["im_id"],
        "obj_id": inst["obj_id"],
        "score": 0.5,
        "R": inst["R"] if R is None else R,
        "t": inst["t"] if t is None else t,
    }


def _projected_extent(mesh, R, t, K):
    """The box of the mesh's vertices by OpenCV's projection (a second implementation), unclipped."""
    import cv2

    rvec, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    uv = cv2.projectPoints(np.asarray(mesh.vertices, np.float64), rvec, np.asarray(t, np.float64), K, None)[0]
    return uv.reshape(-1, 2).min(axis=0), uv.reshape(-1, 2).max(axis=0)


def test_pose_boxes_are_the_image_clipped_extent_of_the_projected_model(tiny_bop):
    from cov2pose.data.detections import detections_from_poses

    root, truth = tiny_bop
    tests = [inst for inst in truth["instances"] if inst["split"] == "test"]
    HEIGHT, WIDTH = tests[0]["image"].shape[:2]
    entries = detections_from_poses(root, "test", [_estimate(inst) for inst in tests])
    assert len(entries) == len(tests)
    for inst, entry in zip(tests, entries, strict=True):
        lo, hi = _projected_extent(truth["meshes"][inst["obj_id"]], inst["R"], inst["t"], inst["K"])
        lo, hi = np.maximum(lo, 0), np.minimum(hi, [WIDTH - 1, HEIGHT - 1])
        assert entry["category_id"] == inst["obj_id"] and entry["image_id"] == inst["im_id"]
        np.testing.assert_allclose(entry["bbox"], [lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]], atol=1e-6)
        assert entry["score"] == 0.5
    # moved so that its projected centre sits on the right border: the box ends there, half of it kept
    inst = tests[0]
    K, z = inst["K"], 500.0
    t = np.array([(WIDTH - 1 - K[0, 2]) * z / K[0, 0], 0.0, z])
    (entry,) = detections_from_poses(root, "test", [_estimate(inst, R=np.eye(3), t=t)])
    lo, hi = _projected_extent(truth["meshes"][inst["obj_id"]], np.eye(3), t, K)
    assert lo[0] < WIDTH - 1 < hi[0]
    assert entry["bbox"][0] == pytest.approx(lo[0]) and entry["bbox"][0] + entry["bbox"][2] == WIDTH - 1


def test_estimates_behind_the_camera_or_off_the_image_give_no_box(tiny_bop):
    from cov2pose.data.detections import detections_from_poses

    root, truth = tiny_bop
    inst = next(inst for inst in truth["instances"] if inst["split"] == "test")
    behind = _estimate(inst, t=np.array([0.0, 0.0, -500.0]))
    straddling = _estimate(inst, t=np.array([0.0, 0.0, 10.0]))  # the 40 mm box crosses the camera plane
    beside = _estimate(inst, t=np.array([5000.0, 0.0, 500.0]))
    assert detections_from_poses(root, "test", [behind, straddling, beside]) == []


def test_an_estimate_of_an_image_the_split_lacks_is_refused_by_name(tiny_bop):
    from cov2pose.data.detections import detections_from_poses

    root, truth = tiny_bop
    inst = next(inst for inst in truth["instances"] if inst["split"] == "test")
    with pytest.raises(ValueError, match=r"image 99 is not in scene_camera.json"):
        detections_from_poses(root, "test", [{**_estimate(inst), "im_id": 99}])
