"""Symmetry detection against shapes whose symmetry groups are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from cov2pose.data.synthetic.symmetry import detect_symmetries, sample_surface


def _detect(mesh, colors=None):
    return detect_symmetries(sample_surface(mesh.vertices, mesh.faces, colors))


def _rotations(result) -> list[np.ndarray]:
    return [np.asarray(m).reshape(4, 4)[:3, :3] for m in result.get("symmetries_discrete", [])]


def test_box_with_three_different_sides_has_the_three_half_turns():
    result = _detect(trimesh.creation.box(extents=(100, 60, 40)))
    assert "symmetries_continuous" not in result
    found = _rotations(result)
    expected = [Rotation.from_euler(a, 180, degrees=True).as_matrix() for a in "xyz"]
    assert len(found) == 3
    for R in expected:
        assert any(np.allclose(R, F, atol=1e-6) for F in found)


def test_square_box_has_the_dihedral_group_of_order_8():
    found = _rotations(_detect(trimesh.creation.box(extents=(60, 60, 40))))
    assert len(found) == 7  # D4 without the identity
    quarter = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    assert any(np.allclose(quarter, F, atol=1e-6) for F in found)


def test_cylinder_has_a_continuous_axis_and_one_flip():
    result = _detect(trimesh.creation.cylinder(radius=30, height=100, sections=64))
    (axis,) = result["symmetries_continuous"]
    assert np.allclose(axis["axis"], [0, 0, 1], atol=1e-6)
    assert np.allclose(axis["offset"], [0, 0, 0], atol=0.5)
    (flip,) = _rotations(result)  # every half turn about a horizontal axis is one of its class
    assert np.allclose(flip @ [0, 0, 1], [0, 0, -1], atol=1e-6)


def test_an_off_centre_tilted_cylinder_is_found_in_its_own_frame():
    mesh = trimesh.creation.cylinder(radius=30, height=100, sections=64)
    R = Rotation.from_euler("xyz", [30, -20, 10], degrees=True).as_matrix()
    mesh.apply_transform(np.block([[R, np.array([[5.0], [-7.0], [12.0]])], [np.zeros((1, 3)), 1]]))
    (axis,) = _detect(mesh)["symmetries_continuous"]
    assert abs(abs(np.dot(axis["axis"], R[:, 2])) - 1) < 1e-3
    offset = np.asarray(axis["offset"]) - [5.0, -7.0, 12.0]  # on the axis through the centre
    assert np.linalg.norm(np.cross(offset, R[:, 2])) < 1.0


@pytest.mark.parametrize("part", ["mark", "none"])
def test_colour_breaks_a_shape_symmetry(part):
    mesh = trimesh.creation.cylinder(radius=30, height=100, sections=64)
    colors = np.ones((len(mesh.vertices), 3))
    if part == "mark":
        colors[mesh.vertices[:, 0] > 20] = [1.0, 0.0, 0.0]
    result = _detect(mesh, colors)
    assert ("symmetries_continuous" in result) == (part == "none")


def test_an_irregular_shape_has_none():
    rng = np.random.default_rng(0)
    mesh = trimesh.convex.convex_hull(rng.normal(size=(40, 3)) * [50, 30, 20])
    assert _detect(mesh) == {}
