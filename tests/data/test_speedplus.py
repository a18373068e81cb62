from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from cov2pose.data.speedplus import SpeedPlusDataset, load_speedplus_camera

K = [[2988.58, 0.0, 960.0], [0.0, 2988.34, 600.0], [0.0, 0.0, 1.0]]


def _write(root, domain="synthetic", label="train.json", n=2):
    (root / domain / "images").mkdir(parents=True, exist_ok=True)
    (root / "camera.json").write_text(
        json.dumps({"cameraMatrix": K, "distCoeffs": [0.1, 0, 0, 0, 0], "Nu": 16, "Nv": 10})
    )
    labels = []
    for i in range(n):
        name = f"img{i + 1:06d}.jpg"
        Image.fromarray(np.full((10, 16, 3), 40 * i, np.uint8)).save(root / domain / "images" / name)
        theta = 0.3 + i
        labels.append(
            {
                "filename": name,
                "q_vbs2tango_true": [np.cos(theta / 2), 0, 0, np.sin(theta / 2)],
                "r_Vo2To_vbs_true": [0.1 * i, -0.2, 5.0 + i],
            }
        )
    (root / domain / label).write_text(json.dumps(labels))
    return labels


def test_pose_is_the_rotation_of_the_quaternion_and_t_in_metres(tmp_path):
    labels = _write(tmp_path)
    ds = SpeedPlusDataset(tmp_path, "synthetic/train")
    assert len(ds) == 2
    for i, lab in enumerate(labels):
        s = ds[i]
        theta = 0.3 + i
        c, si = np.cos(theta), np.sin(theta)
        # closed form: a rotation by theta about z
        np.testing.assert_allclose(s["R"], [[c, -si, 0], [si, c, 0], [0, 0, 1]], atol=1e-6)
        np.testing.assert_allclose(s["t"], lab["r_Vo2To_vbs_true"], rtol=1e-6)
        np.testing.assert_allclose(s["K"], K, rtol=1e-6)
        assert s["im_id"] == i + 1 and s["orig_size"] == (10, 16) and s["mask"] is None
    R, t = ds.poses()
    np.testing.assert_allclose(R, [ds[i]["R"] for i in range(2)], atol=1e-6)
    np.testing.assert_allclose(t, [lab["r_Vo2To_vbs_true"] for lab in labels])
    q = Rotation.random(random_state=3).as_quat()  # scalar-last; an independent implementation
    labels[0]["q_vbs2tango_true"] = list(np.roll(q, 1))
    (tmp_path / "synthetic" / "train.json").write_text(json.dumps(labels))
    np.testing.assert_allclose(
        SpeedPlusDataset(tmp_path)[0]["R"], Rotation.from_quat(q).as_matrix(), atol=1e-6
    )


def test_camera_from_focal_length_and_pixel_pitch(tmp_path):
    (tmp_path / "camera.json").write_text(
        json.dumps({"fx": 0.0176, "fy": 0.0176, "ppx": 5.86e-6, "ppy": 5.86e-6, "ccx": 960, "ccy": 600})
    )
    K_read, dist = load_speedplus_camera(tmp_path)
    assert K_read[0, 0] == pytest.approx(0.0176 / 5.86e-6) and K_read[1, 2] == 600
    np.testing.assert_array_equal(dist, np.zeros(5))


def test_errors_name_the_file(tmp_path):
    labels = _write(tmp_path, "lightbox", "test.json")
    with pytest.raises(ValueError, match="split='lightbox'"):
        SpeedPlusDataset(tmp_path, "lightbox")
    with pytest.raises(FileNotFoundError, match="sunlamp"):
        SpeedPlusDataset(tmp_path, "sunlamp/test")
    del labels[1]["r_Vo2To_vbs_true"]
    (tmp_path / "lightbox" / "test.json").write_text(json.dumps(labels))
    with pytest.raises(ValueError, match=r"test.json: entry 1: KeyError\('r_Vo2To_vbs_true'\)"):
        SpeedPlusDataset(tmp_path, "lightbox/test")
    _write(tmp_path, "lightbox", "test.json")
    (tmp_path / "lightbox" / "images" / "img000002.jpg").unlink()
    with pytest.raises(FileNotFoundError, match="img000002.jpg"):
        SpeedPlusDataset(tmp_path, "lightbox/test")
    ds = SpeedPlusDataset(tmp_path, "lightbox/test", skip_bad=True)
    assert len(ds) == 1 and ds.num_skipped == 1
