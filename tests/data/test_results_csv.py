from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cov2pose.data.results import HEADER, read_results_csv, results_filename, write_results_csv


def _rows(n=5, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        row = {
            "scene_id": 48 + i // 3,
            "im_id": 1000 + i,
            "obj_id": 1 + i % 3,
            "R": Rotation.random(random_state=i).as_matrix(),
            "t": rng.normal(0, 300, 3) + [0, 0, 800],
        }
        if i % 2:
            row["score"], row["time"] = float(rng.uniform()), 0.25 * i
        else:
            row["t"] = row["t"].reshape(3, 1)  # bop_toolkit keeps t as (3, 1)
        rows.append(row)
    return rows


def _bop_toolkit_style_reader(path):
    """Independent minimal reader following bop_toolkit's load_bop_results (version bop19)."""
    out = []
    with open(path) as f:
        for line_id, line in enumerate(f, start=1):
            if line_id == 1 and "scene_id,im_id,obj_id,score,R,t,time" in line:
                continue
            e = line.split(",")
            assert len(e) == 7
            out.append(
                {
                    "scene_id": int(e[0]),
                    "im_id": int(e[1]),
                    "obj_id": int(e[2]),
                    "score": float(e[3]),
                    "R": np.array(list(map(float, e[4].split()))).reshape((3, 3)),
                    "t": np.array(list(map(float, e[5].split()))).reshape((3, 1)),
                    "time": float(e[6]),
                }
            )
    return out


def test_round_trip_is_exact_and_defaults_are_filled(tmp_path):
    rows = _rows()
    path = write_results_csv(tmp_path / "m_lmo-test.csv", rows)
    back = read_results_csv(path)
    assert len(back) == len(rows)
    for row, b in zip(rows, back, strict=True):
        assert (b["scene_id"], b["im_id"], b["obj_id"]) == (row["scene_id"], row["im_id"], row["obj_id"])
        np.testing.assert_array_equal(b["R"], row["R"])  # repr of doubles: bit-exact
        np.testing.assert_array_equal(b["t"], np.reshape(row["t"], 3))
        assert b["score"] == row.get("score", 1.0) and b["time"] == row.get("time", -1.0)


def test_file_reads_with_a_bop_toolkit_style_reader(tmp_path):
    rows = _rows()
    path = write_results_csv(tmp_path / "m_lmo-test.csv", rows)
    text = path.read_text().splitlines()
    assert text[0] == HEADER and len(text) == len(rows) + 1
    parsed = _bop_toolkit_style_reader(path)
    for row, p in zip(rows, parsed, strict=True):
        np.testing.assert_array_equal(p["R"], row["R"])
        np.testing.assert_array_equal(p["t"], np.reshape(row["t"], (3, 1)))
        assert p["time"] == row.get("time", -1)


def test_bad_rows_raise_and_leave_the_existing_file_intact(tmp_path):
    path = write_results_csv(tmp_path / "m_lmo-test.csv", _rows(2))
    before = path.read_text()
    bad = _rows(3)
    bad[2]["R"] = np.eye(2)
    with pytest.raises(ValueError, match=r"rows\[2\]: R has 4 values"):
        write_results_csv(path, bad)
    bad[2]["R"] = np.full((3, 3), np.nan)
    with pytest.raises(ValueError, match="finite"):
        write_results_csv(path, bad)
    with pytest.raises(ValueError, match="missing key 'obj_id'"):
        write_results_csv(path, [{"scene_id": 1, "im_id": 2, "R": np.eye(3), "t": np.zeros(3)}])
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m_lmo-test.csv"]


def test_malformed_file_names_path_and_line(tmp_path):
    path = tmp_path / "x_lmo-test.csv"
    path.write_text(HEADER + "\n1,2,3,1.0,1 0 0 0 1 0 0 0 1,0 0 5,-1\n1,2,3,1.0,1 0 0,0 0 5,-1\n")
    with pytest.raises(ValueError, match=r"x_lmo-test.csv:3: R has 3 values"):
        read_results_csv(path)
    with pytest.raises(FileNotFoundError, match="nope.csv"):
        read_results_csv(tmp_path / "nope.csv")


def test_results_filename_follows_bop_naming():
    assert results_filename("cov2pose", "lmo") == "cov2pose_lmo-test.csv"
    with pytest.raises(ValueError, match="without '_'"):
        results_filename("cov_2", "lmo")
