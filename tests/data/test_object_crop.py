"""Virtual-camera crops: the rotation to the box's ray (closed form and scipy), the warp against the
projection of the 3D model in the virtual camera, the depth against a plane's closed form and against the BOP
evaluator's VSD of the true poses, the pose round trip through a results CSV, and the file rules."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cov2pose.cli import main
from cov2pose.data.bop import BOPObjectDataset
from cov2pose.data.bop_io import load_model_points, load_scene
from cov2pose.data.object_crop import (
    CropSpec,
    crop_dataset,
    crops_made_with,
    pose_from_virtual,
    pose_to_virtual,
    rotation_to_ray,
    uncrop_results,
    virtual_intrinsics,
    warp_depth,
)
from cov2pose.data.results import read_results_csv, write_results_csv

K = np.array([[300.0, 0.0, 160.0], [0.0, 310.0, 120.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("uv", [(160.0, 120.0), (10.0, 5.0), (300.0, 230.0), (161.0, 40.0)])
def test_the_rotation_turns_the_pixel_ray_onto_the_axis_by_the_smallest_angle(uv):
    R_v = rotation_to_ray(K, np.array(uv))
    ray = np.linalg.solve(K, [uv[0], uv[1], 1.0])
    ray /= np.linalg.norm(ray)
    np.testing.assert_allclose(R_v @ ray, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(R_v @ R_v.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R_v) == pytest.approx(1.0)
    scipy_R, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [ray])  # the minimal rotation for one pair
    np.testing.assert_allclose(R_v, scipy_R.as_matrix(), atol=1e-9)


def test_poses_round_trip_and_frame_free_errors_are_unchanged():
    rng = np.random.default_rng(0)
    R_v = rotation_to_ray(K, np.array([30.0, 200.0]))
    R, R_est = Rotation.random(2, random_state=1).as_matrix()
    t, t_est = rng.normal(size=(2, 3)) * 50 + [0, 0, 600]
    back = pose_from_virtual(*pose_to_virtual(R, t, R_v), R_v)
    np.testing.assert_allclose(back[0], R, atol=1e-12)
    np.testing.assert_allclose(back[1], t, atol=1e-9)
    points = rng.normal(size=(50, 3)) * 40
    Rv, tv = pose_to_virtual(R, t, R_v)
    Rv_est, tv_est = pose_to_virtual(R_est, t_est, R_v)
    add = np.linalg.norm(points @ R.T + t - points @ R_est.T - t_est, axis=1).mean()
    add_v = np.linalg.norm(points @ Rv.T + tv - points @ Rv_est.T - tv_est, axis=1).mean()
    assert add_v == pytest.approx(add)
    assert np.linalg.norm(tv - tv_est) == pytest.approx(np.linalg.norm(t - t_est))


def test_the_virtual_depth_of_a_plane_is_the_closed_form():
    """Source depth of the plane n . X = c; the virtual camera sees the same plane turned by R_v."""
    n, c = np.array([0.1, -0.2, 1.0]), 800.0
    v, u = np.mgrid[0:240, 0:320].astype(np.float64)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    depth = c / (rays @ n)  # z of the point on the ray through (u, v): X = z * ray
    R_v = rotation_to_ray(K, np.array([60.0, 50.0]))
    K_v = virtual_intrinsics(400.0, 64)
    got = warp_depth(depth, K, K_v, R_v, 64)
    vv, uu = np.mgrid[0:64, 0:64].astype(np.float64)
    rays_v = np.stack([(uu - K_v[0, 2]) / 400.0, (vv - K_v[1, 2]) / 400.0, np.ones_like(uu)], axis=-1)
    expected = c / (rays_v @ (R_v @ n))  # the plane in the virtual frame: (R_v n) . X' = c
    # nearest-neighbour resampling: within the depth change across one source pixel
    np.testing.assert_allclose(got, expected, rtol=5e-3)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """Duck and cup in 4 training and 3 test images of 128 x 96 with depth."""
    from cov2pose.data.synthetic import generate_dataset

    root = tmp_path_factory.mktemp("crop") / "data"
    generate_dataset(
        root, objects=["duck", "cup"], width=128, height=96, occluders=1, progress=False, n_train=4,
        n_test=3, preview=False,
    )  # fmt: skip
    return root


@pytest.fixture(scope="module")
def cropped(source, tmp_path_factory):
    out = tmp_path_factory.mktemp("crop_out") / "cropped"
    return crop_dataset(source, out, ["train_pbr", "test"], [1, 2], CropSpec(size=64))


def test_each_instance_becomes_one_centred_image_with_its_pose_in_the_virtual_camera(source, cropped):
    for split in ("train_pbr", "test"):
        for obj_id in (1, 2):
            src = BOPObjectDataset(source, split, obj_id, min_visib_fract=0.0)
            dst = BOPObjectDataset(cropped, split, obj_id, min_visib_fract=0.0)
            assert len(dst) == len(src) > 0
            _, t = dst.poses()
            _, t_src = src.poses()
            np.testing.assert_allclose(
                np.sort(np.linalg.norm(t, axis=1)), np.sort(np.linalg.norm(t_src, axis=1))
            )
            assert (np.abs(t[:, :2]) < 0.35 * t[:, 2:]).all()  # near the axis: the box centre is


def test_the_warped_mask_is_where_the_model_projects_in_the_virtual_camera(cropped):
    """Image warping (the source mask through H) against geometry (the 3D model through K_v, R', t'): every
    projected vertex within a pixel of the warped silhouette, and a 2-pixel shift of the projection is not."""
    import cv2

    from cov2pose.data.base import read_mask

    points = load_model_points(cropped, 1)
    scene = load_scene(cropped / "test" / "000000", obj_id=1)
    for inst in scene.instances:
        uvw = (points @ inst.R.T + inst.t) @ scene.cam_K[inst.im_id].T
        mask = read_mask(scene.scene_dir / "mask" / f"{inst.im_id:06d}_000000.png")
        near = cv2.dilate(mask, np.ones((3, 3), np.uint8))

        at = {shift: _covered(near, uvw, shift) for shift in ((0, 0), (2, 0), (-2, 0), (0, 2), (0, -2))}
        assert at[(0, 0)] > 0.995
        assert max(v for s, v in at.items() if s != (0, 0)) < at[(0, 0)] - 0.01


def _covered(mask, uvw, shift) -> float:
    """The fraction of projected points (uvw (P, 3)) shifted by ``shift`` px that fall on ``mask``."""
    uv = np.round(uvw[:, :2] / uvw[:, 2:] + np.asarray(shift)).astype(int)
    inside = (uv >= 0).all(1) & (uv < mask.shape[0]).all(1)
    assert inside.mean() > 0.8
    return float(mask[uv[inside, 1], uv[inside, 0]].mean())


def test_the_evaluator_scores_the_true_poses_of_the_crops_at_full_recall(cropped):
    """VSD renders the model at the pose with K_v and compares it with the warped depth: all three AR
    terms at 100 only if image, depth, intrinsics and pose agree."""
    from cov2pose.engine.inference.bop_ar import object_recall_counts

    dataset = BOPObjectDataset(cropped, "test", 1, min_visib_fract=0.0)
    R, t = dataset.poses()
    keys = [(s, i) for s, i, _ in dataset.keys()]
    counts, reason = object_recall_counts(cropped, "test", 1, keys, R, t, np.ones(len(R)))
    assert reason is None
    assert counts.scores() == {"ar_vsd": 100.0, "ar_mssd": 100.0, "ar_mspd": 100.0, "ar": 100.0}


def test_results_map_back_to_the_source_images_and_cameras(source, cropped, tmp_path):
    dataset = BOPObjectDataset(cropped, "test", 2, min_visib_fract=0.0)
    R, t = dataset.poses()
    rows = [
        {"scene_id": s, "im_id": i, "obj_id": 2, "R": R[n], "t": t[n]}
        for n, (s, i, _) in enumerate(dataset.keys())
    ]
    write_results_csv(tmp_path / "crops.csv", rows)
    uncrop_results(tmp_path / "crops.csv", cropped, tmp_path / "source.csv")
    truth = BOPObjectDataset(source, "test", 2, min_visib_fract=0.0)
    R_src, t_src = truth.poses()
    by_image = {(s, i): n for n, (s, i, _) in enumerate(truth.keys())}
    for row in read_results_csv(tmp_path / "source.csv"):
        n = by_image[(row["scene_id"], row["im_id"])]
        np.testing.assert_allclose(row["R"], R_src[n], atol=1e-9)
        np.testing.assert_allclose(row["t"], t_src[n], atol=1e-6)


def test_a_row_of_no_cropped_image_is_refused_by_name(cropped, tmp_path):
    rows = [{"scene_id": 0, "im_id": 999, "obj_id": 1, "R": np.eye(3), "t": [0.0, 0.0, 500.0]}]
    write_results_csv(tmp_path / "bad.csv", rows)
    with pytest.raises(ValueError, match="image 999 is not a cropped image"):
        uncrop_results(tmp_path / "bad.csv", cropped, tmp_path / "out.csv")


def test_the_focal_length_puts_the_median_box_at_size_over_box_scale(cropped):
    import json

    info = json.loads((cropped / "crop_info.json").read_text())
    dataset = BOPObjectDataset(cropped, "train_pbr", 1, min_visib_fract=0.0)
    assert info["size"] == 64 and all(b.startswith("bbox_visib") for b in info["box"].values())
    sides = []
    for scene_id in {s for s, _, _ in dataset.keys()}:
        gt_info = json.loads((cropped / "train_pbr" / f"{scene_id:06d}" / "scene_gt_info.json").read_text())
        sides += [max(e[0]["bbox_visib"][2:]) + 1 for e in gt_info.values()]
    assert np.median(sides) == pytest.approx(64 / 1.5, rel=0.25)  # objects 1 and 2 chose the focal together


def test_the_cli_writes_a_new_dataset_and_refuses_a_folder_with_files(source, tmp_path, capsys):
    assert main(["crop", str(source), str(tmp_path / "c"), "--objects", "1", "--size", "32"]) == 0
    assert len(BOPObjectDataset(tmp_path / "c", "test", 1, min_visib_fract=0.0)) > 0
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    assert main(["crop", str(source), str(tmp_path / "full"), "--objects", "1"]) == 2
    assert "is not an empty folder" in capsys.readouterr().err
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"


def test_crops_are_made_with_their_own_arguments_only(source, cropped, tmp_path):
    """``crops_made_with`` holds for the arguments that made the crops (cropping again with them writes the
    same image bytes) and fails when any of them differs, or the detections file's bytes change."""
    import filecmp

    splits, spec = ["train_pbr", "test"], CropSpec(size=64)
    assert crops_made_with(cropped, source, splits, [1, 2], spec, None)
    again = crop_dataset(source, tmp_path / "again", splits, [1, 2], spec)
    images = sorted(p.relative_to(cropped) for p in cropped.rglob("*.jpg")) + sorted(
        p.relative_to(cropped) for p in cropped.rglob("*.png")
    )
    assert images and all(filecmp.cmp(cropped / p, again / p, shallow=False) for p in images)
    for other in (
        dict(size=48),
        dict(focal=200.0),
        dict(box_scale=2.0),
        dict(min_visib_fract=0.5),
        dict(jitter=0.1),
        dict(jitter=0.0, seed=3),
    ):
        changed = CropSpec(**{"size": 64, **other})
        made = crops_made_with(cropped, source, splits, [1, 2], changed, None)
        assert made == (other == dict(jitter=0.0, seed=3)), other  # the seed only moves jittered boxes
    assert not crops_made_with(cropped, source, splits, [1], spec, None)
    assert not crops_made_with(cropped, source, ["train_pbr"], [1, 2], spec, None)
    assert not crops_made_with(tmp_path / "none", source, splits, [1, 2], spec, None)
    det = _write(tmp_path / "det.json", _detections_of_truth(source))
    assert not crops_made_with(cropped, source, splits, [1, 2], spec, det)
    detected = crop_dataset(source, tmp_path / "detected", splits, [1, 2], spec, False, det)
    assert crops_made_with(detected, source, splits, [1, 2], spec, det)
    _write(det, _detections_of_truth(source, shift=(2.0, 0.0)))  # the same path, other boxes
    assert not crops_made_with(detected, source, splits, [1, 2], spec, det)


def test_objects_without_instances_are_refused_by_name(source, tmp_path):
    with pytest.raises(ValueError, match=r"train_pbr: no instance of objects \[7\]"):
        crop_dataset(source, tmp_path / "none", ["train_pbr", "test"], [7])
    assert not (tmp_path / "none").exists()


def test_bad_specs_are_refused_with_the_argument_named():
    with pytest.raises(ValueError, match="size=4"):
        CropSpec(size=4)
    with pytest.raises(ValueError, match="box_scale=0.5"):
        CropSpec(box_scale=0.5)
    with pytest.raises(ValueError, match="focal=-1"):
        CropSpec(focal=-1.0)


def _detections_of_truth(source, shift=(0.0, 0.0), drop=()):
    """A detections file's entries: every test instance's bbox_visib moved by ``shift`` px, except the
    (scene, image, object) keys in ``drop``."""
    import json

    entries = []
    for scene_dir in sorted((source / "test").iterdir()):
        gt = json.loads((scene_dir / "scene_gt.json").read_text())
        info = json.loads((scene_dir / "scene_gt_info.json").read_text())
        for im_id, instances in gt.items():
            for inst, inst_info in zip(instances, info[im_id], strict=True):
                key = (int(scene_dir.name), int(im_id), inst["obj_id"])
                x, y, w, h = inst_info["bbox_visib"]
                if key in drop or w <= 0:
                    continue
                box = [x + shift[0], y + shift[1], w, h]
                entries.append(
                    dict(zip(("scene_id", "image_id", "category_id"), key, strict=True), bbox=box, score=0.9)
                )
    return entries


def _write(path, content):
    import json

    path.write_text(json.dumps(content))
    return path


def test_crops_around_the_truths_boxes_as_detections_are_the_ground_truth_crops(source, cropped, tmp_path):
    det = _write(tmp_path / "det.json", _detections_of_truth(source))
    again = crop_dataset(
        source, tmp_path / "det_crops", ["train_pbr", "test"], [1, 2], CropSpec(size=64), True, det
    )
    for obj_id in (1, 2):
        ours = BOPObjectDataset(again, "test", obj_id, min_visib_fract=0.0)
        theirs = BOPObjectDataset(cropped, "test", obj_id, min_visib_fract=0.0)
        for got, expected in zip(ours.poses(), theirs.poses(), strict=True):
            np.testing.assert_allclose(got, expected, atol=1e-9)
    import json

    info = json.loads((again / "crop_info.json").read_text())
    assert info["box"]["test"].startswith("detections of") and info["box"]["train_pbr"].startswith(
        "bbox_visib"
    )
    assert info["targets_without_detection"] == {}


def test_a_shifted_detection_moves_the_crop_and_the_pose_follows_the_image(source, tmp_path):
    import json

    det = _write(tmp_path / "det.json", _detections_of_truth(source, shift=(6.0, -4.0)))
    out = crop_dataset(source, tmp_path / "shifted", ["test"], [1], CropSpec(size=64, focal=120.0), True, det)
    scene = load_scene(out / "test" / "000000", obj_id=1)
    provenance = json.loads((out / "test" / "000000" / "crop_scene_info.json").read_text())
    truth = json.loads((source / "test" / "000000" / "scene_gt_info.json").read_text())
    points = load_model_points(out, 1)
    from cov2pose.data.base import read_mask

    for inst in scene.instances:
        entry = provenance[str(inst.im_id)]
        x, y, w, h = truth[str(entry["im_id"])][entry["gt_id"]]["bbox_visib"]
        assert entry["box"] == [x + 6.0, y - 4.0, w, h]
        uvw = (points @ inst.R.T + inst.t) @ scene.cam_K[inst.im_id].T
        centre = (uvw[:, :2] / uvw[:, 2:]).mean(0)
        assert (
            centre[0] < 32 - 1.0 and centre[1] > 32 + 0.5
        )  # the box moved right and up: the object left, down
        mask = read_mask(scene.scene_dir / "mask" / f"{inst.im_id:06d}_000000.png")
        assert _covered(cv2_dilate(mask), uvw, (0, 0)) > 0.995  # image and pose still agree


def cv2_dilate(mask):
    import cv2

    return cv2.dilate(mask, np.ones((3, 3), np.uint8))


def test_targets_without_a_detection_get_no_image_and_are_recorded(source, tmp_path, capsys):
    det = _write(tmp_path / "det.json", _detections_of_truth(source, drop={(0, 1, 1)}))
    out = tmp_path / "missed"
    assert main(["crop", str(source), str(out), "--objects", "1", "--size", "32", "--splits", "test",
                 "--focal", "60", "--detections", str(det), "--no-progress"]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert "test: 1 targets have no detection" in printed and "detections of" in printed
    from cov2pose.data.object_crop import crop_provenance

    boxes, missed = crop_provenance(out, "test")
    assert boxes.startswith("detections of") and missed == {1: 1}
    assert (
        len(BOPObjectDataset(out, "test", 1, min_visib_fract=0.0))
        == len(BOPObjectDataset(source, "test", 1, min_visib_fract=0.0)) - 1
    )
    assert crop_provenance(source, "test") == (None, {})  # not a cropped dataset


def test_jitter_moves_training_boxes_within_its_fraction_reproducibly(source, tmp_path):
    import json

    def boxes(out):
        found = {}
        for split in ("train_pbr", "test"):
            for scene_dir in sorted((out / split).iterdir()):
                provenance = json.loads((scene_dir / "crop_scene_info.json").read_text())
                for entry in provenance.values():
                    found[(split, scene_dir.name, entry["im_id"], entry["gt_id"])] = np.array(entry["box"])
        return found

    spec = CropSpec(size=32, focal=60.0, jitter=0.2, seed=3)
    plain = boxes(
        crop_dataset(source, tmp_path / "a", ["train_pbr", "test"], [1], CropSpec(size=32, focal=60.0))
    )
    first = boxes(crop_dataset(source, tmp_path / "b", ["train_pbr", "test"], [1], spec))
    second = boxes(crop_dataset(source, tmp_path / "c", ["train_pbr", "test"], [1], spec))
    other = boxes(
        crop_dataset(source, tmp_path / "d", ["train_pbr", "test"], [1], CropSpec(32, 60.0, jitter=0.2))
    )
    moves = []
    for key, box in plain.items():
        moved = first[key] - box
        np.testing.assert_array_equal(first[key], second[key])
        np.testing.assert_array_equal(moved[2:], 0.0)  # the size is kept: the focal length fixes the scale
        if key[0] == "test":
            np.testing.assert_array_equal(moved, 0.0)
        else:
            assert (np.abs(moved[:2]) <= 0.2 * box[2:]).all()
            moves.append(moved[:2])
    assert np.abs(moves).max() > 0.0
    assert any((other[k] != first[k]).any() for k in plain if k[0] == "train_pbr")  # the seed decides


def test_jitter_outside_a_fraction_of_the_box_is_refused():
    with pytest.raises(ValueError, match="jitter=0.7"):
        CropSpec(jitter=0.7)
