"""Symmetries reach models_info.json the BOP way: declared (catalogue), detected (meshes) or stated."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cov2pose.cli import main
from cov2pose.data.bop import load_models_info, symmetric_obj_ids
from cov2pose.data.synthetic.symmetry import stated_symmetries


@pytest.fixture
def box_mesh(tmp_path):
    path = tmp_path / "box.ply"
    trimesh.creation.box(extents=(0.10, 0.06, 0.04)).export(path)  # metres: read as 100 x 60 x 40 mm
    return path


def _synth(out, *extra):
    args = ["synth", str(out), "--train", "2", "--test", "1", "--width", "96", "--height", "72"]
    assert main([*args, "--occluders", "0", *extra]) == 0
    return load_models_info(out)


def test_catalogue_cup_is_declared_and_a_mesh_is_detected(tmp_path, box_mesh):
    info = _synth(tmp_path / "d", "--objects", "cup", "duck", "--mesh", str(box_mesh))
    (axis,) = info[1]["symmetries_continuous"]
    assert np.allclose(axis["axis"], [0, 0, 1])
    assert "symmetries_continuous" not in info[2] and "symmetries_discrete" not in info[2]
    flips = [np.asarray(m).reshape(4, 4) for m in info[3]["symmetries_discrete"]]
    assert len(flips) == 3 and all(np.allclose(np.abs(np.diag(T)), 1) for T in flips)
    assert symmetric_obj_ids("synthetic", info) == frozenset({1, 3})  # ADD-S for the cup and the box


def test_a_stated_symmetry_replaces_detection(tmp_path, box_mesh):
    info = _synth(
        tmp_path / "d",
        "--mesh",
        str(box_mesh),
        "--symmetry",
        "box=none",
        "--objects",
        "cup",
        "--symmetry",
        "cup=discrete:z:4",
    )
    turns = [np.asarray(m).reshape(4, 4)[:3, :3] for m in info[1]["symmetries_discrete"]]
    assert len(turns) == 3 and "symmetries_continuous" not in info[1]
    assert not any(k.startswith("symmetries") for k in info[2])


@pytest.mark.parametrize("bad", ["round", "continuous:w", "discrete:z", "discrete:z:1"])
def test_a_bad_statement_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=bad.replace(":", ".")):
        stated_symmetries(bad, np.zeros(3))


def test_cli_refuses_a_symmetry_for_an_unknown_object(tmp_path, capsys):
    code = main(
        [
            "synth",
            str(tmp_path / "d"),
            "--objects",
            "duck",
            "--train",
            "1",
            "--test",
            "0",
            "--symmetry",
            "teapot=none",
        ]
    )
    assert code != 0
    err = capsys.readouterr().err
    assert "teapot" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "d" / "models").exists()
