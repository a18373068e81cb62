from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from cov2pose.data.base import ImageReadError
from cov2pose.data.cambridge import CambridgeLandmarksDataset, read_cambridge_split

HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"


def _write_scene(root, n=3, seed=0):
    rng = np.random.default_rng(seed)
    rows, truth = [], []
    for i in range(n):
        rel = f"seq{1 + i % 2}/frame{i + 1:05d}.png"
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        image = rng.integers(0, 256, (12, 20, 3), dtype=np.uint8)
        Image.fromarray(image).save(root / rel)
        c = rng.normal(0, 20, 3)
        x, y, z, w = Rotation.random(random_state=i).as_quat()  # scipy: scalar-last
        q = np.array([w, x, y, z]) * (-1 if i == 1 else 1)  # a negative-w row: same rotation
        rows.append(f"{rel} {' '.join(repr(float(v)) for v in c)} {' '.join(repr(float(v)) for v in q)}")
        truth.append({"path": root / rel, "c": c, "q": q, "image": image})
    (root / "dataset_train.txt").write_text(HEADER + "\n".join(rows) + "\n")
    return truth


def test_samples_carry_camera_centre_and_world_to_camera_rotation(tmp_path):
    truth = _write_scene(tmp_path)
    ds = CambridgeLandmarksDataset(tmp_path, "train")
    assert len(ds) == 3
    for s, exp in zip([ds[i] for i in range(3)], truth, strict=True):
        R_expected = Rotation.from_quat(np.roll(exp["q"], -1)).as_matrix()
        np.testing.assert_allclose(s["R"], R_expected, atol=1e-6)
        np.testing.assert_allclose(s["position"], exp["c"], rtol=1e-6)
        # x_cam = R x_world + t = R (x_world - c): the camera centre maps to the camera origin
        np.testing.assert_allclose(s["R"] @ exp["c"] + s["t"], 0, atol=1e-4)
        assert s["q"][0] >= 0 and abs(abs(np.dot(s["q"], exp["q"])) - 1) < 1e-6
        np.testing.assert_array_equal(s["image"], exp["image"])
        assert s["mask"] is None and s["orig_size"] == (12, 20)
        np.testing.assert_array_equal(s["K"], np.zeros((3, 3)))
    R, t = ds.poses()
    np.testing.assert_allclose(t, [ds[i]["t"] for i in range(3)], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(R, [ds[i]["R"] for i in range(3)], atol=1e-6)
    assert ds[2]["scene_id"] == 1 and ds[1]["scene_id"] == 2 and ds[2]["im_id"] == 3


def test_malformed_rows_missing_files_and_bad_images(tmp_path):
    truth = _write_scene(tmp_path)
    path = tmp_path / "dataset_train.txt"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:4] + ["seq1/frame00009.png 1 2 3 0.5 0.5"]) + "\n")
    with pytest.raises(ValueError, match=r"dataset_train.txt:5: 6 fields"):
        read_cambridge_split(path)
    with pytest.raises(FileNotFoundError, match="dataset_test.txt"):
        CambridgeLandmarksDataset(tmp_path, "test")
    path.write_text("\n".join(lines) + "\n")
    truth[0]["path"].write_bytes(b"broken")
    with pytest.raises(ImageReadError, match="frame00001.png"):
        CambridgeLandmarksDataset(tmp_path, "train")[0]
    ds = CambridgeLandmarksDataset(tmp_path, "train", skip_bad=True, intrinsics=np.eye(3))
    assert len(ds) == 2 and ds.num_skipped == 1
    np.testing.assert_array_equal(ds[0]["K"], np.eye(3))
    truth[1]["path"].unlink()
    with pytest.raises(FileNotFoundError, match="frame00002.png"):
        CambridgeLandmarksDataset(tmp_path, "train")
