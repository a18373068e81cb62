"""Symmetry detection against shapes whose symmetry groups are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from cov2pose.data.synthetic.symmetry import (
    detect_symmetries,
    model_symmetries,
    sample_surface,
    texture_at_match_scale,
)
from cov2pose.render import RenderMesh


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


def _box_printed_alike_front_and_back(extra_front_mark: bool = False):
    """The printed box with a new print: front and back (+-y) alike, the two ends (+-x) alike, top and bottom
    plain. Each printed face has a coarse block in one corner (no half turn of the face keeps it) under a
    fine per-texel noise. So the half turn about z is a symmetry of the appearance and no other rotation is;
    ``extra_front_mark`` adds a second block to the front only, which breaks the half turn too."""
    from cov2pose.data.synthetic.printed_box import FACES, printed_box_model

    mesh = printed_box_model().mesh
    height, width = mesh.texture.shape[:2]
    texture = np.full_like(mesh.texture, 128)
    rng = np.random.default_rng(0)
    prints: dict[int, np.ndarray] = {}
    for k, (normal, *_) in enumerate(FACES):
        axis = int(np.argmax(np.abs(normal)))
        cols = np.round(mesh.uv[4 * k : 4 * k + 4, 0] * width).astype(int)
        rows = np.round((1.0 - mesh.uv[4 * k : 4 * k + 4, 1]) * height).astype(int)
        region = np.s_[rows.min() : rows.max(), cols.min() : cols.max()]
        if axis == 2:
            continue  # top and bottom: plain
        if axis not in prints:
            shape = texture[region].shape
            face = rng.integers(60, 200, size=shape, dtype=np.uint8)  # the fine print
            face[: shape[0] // 3, : shape[1] // 3] = (20, 20, 160)  # the coarse block, top left
            prints[axis] = face
        texture[region] = prints[axis]
        if extra_front_mark and tuple(normal) == (0, 1, 0):  # a third of the face each way, bottom right
            face_h, face_w = prints[axis].shape[:2]
            texture[region][-face_h // 3 :, -face_w // 3 :] = (230, 230, 30)
    return RenderMesh(mesh.vertices, mesh.faces, mesh.normals, mesh.uv, texture)


def test_a_fine_print_alike_front_and_back_keeps_the_half_turn_the_coarse_print_allows():
    mesh = _box_printed_alike_front_and_back()
    half_turn = Rotation.from_euler("z", 180, degrees=True).as_matrix()
    assert _rotations(model_symmetries(mesh)) == [pytest.approx(half_turn, abs=1e-6)]
    # compared texel by texel the fine print differs between any two neighbouring samples: no symmetry
    raw = sample_surface(mesh.vertices, mesh.faces, None, mesh.uv, mesh.texture)
    assert detect_symmetries(raw) == {}


def test_a_coarse_mark_on_one_face_still_breaks_the_half_turn():
    assert model_symmetries(_box_printed_alike_front_and_back(extra_front_mark=True)) == {}


def test_the_texture_is_smoothed_at_the_match_radius_on_the_surface():
    """A 100 x 100 mm square mapped onto a 200 x 200 texture has 2 texels per mm: a match radius of 3 mm
    blurs an impulse into a Gaussian of standard deviation 6 texels."""
    vertices = np.array([[0.0, 0, 0], [100, 0, 0], [100, 100, 0], [0, 100, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    impulse = np.zeros((200, 200, 3), dtype=np.float32)
    impulse[100, 100] = 1.0
    blurred = texture_at_match_scale(impulse, uv, vertices, faces, radius=3.0)[..., 0]
    texel = 200 / blurred.shape[1]  # in the input's texels (a wide blur may come on a smaller texture)
    centres = (np.arange(blurred.shape[1]) + 0.5) * texel
    profile = blurred.sum(axis=0) / blurred.sum()
    mean = profile @ centres
    assert mean == pytest.approx(100.5, abs=0.5)
    assert np.sqrt(profile @ (centres - mean) ** 2) == pytest.approx(6.0, rel=0.03)


def test_a_wide_blur_on_a_large_texture_comes_on_fewer_texels_and_reads_alike():
    vertices = np.array([[0.0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]])
    faces, uv = np.array([[0, 1, 2], [0, 2, 3]]), np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    texture = np.zeros((2000, 2000, 3), dtype=np.uint8)
    texture[:, 1000:] = 200  # left half dark, right half light
    smoothed = texture_at_match_scale(texture, uv, vertices, faces, radius=1.0)  # sigma 200 texels
    assert smoothed.shape[0] < 200 and smoothed.shape[1] < 200
    row = smoothed[smoothed.shape[0] // 2, :, 0].astype(float)
    assert row[0] < 10 and row[-1] > 190  # far from the edge: the halves' own colours
    assert 80 < row[len(row) // 2] < 120  # at the edge: their mean
