"""The printed box: a closed cuboid of the stated extents whose half turns keep its silhouette and change its
image (only the print breaks the shape's symmetry), so neither the detector nor models_info declares one."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation
from synth_helpers import read_json

from cov2pose.data.synthetic import generate_dataset, load_object_mesh, mesh_diameter
from cov2pose.data.synthetic.printed_box import BOX_EXTENTS_MM, FACES, face_print
from cov2pose.data.synthetic.symmetry import model_symmetries
from cov2pose.render import Instance, Light, Renderer, RenderMesh, project_points

EXTENTS = np.array([60.0, 40.0, 90.0])  # the box's sides along x, y, z (mm), as its docstring states
SPACE_DIAGONAL = float(np.sqrt(60.0**2 + 40.0**2 + 90.0**2))
WIDTH, HEIGHT = 128, 96
K = np.array([[150.0, 0.0, WIDTH / 2], [0.0, 150.0, HEIGHT / 2], [0.0, 0.0, 1.0]])
FLAT_LIGHT = Light(ambient=1.0, diffuse=0.0)  # the rendered colour is the texture's


@pytest.fixture(scope="module")
def box():
    return load_object_mesh("printed_box")


@pytest.fixture(scope="module")
def renderer(box):
    r = Renderer(WIDTH, HEIGHT)
    r.add_mesh("printed", box.mesh)
    plain = RenderMesh(box.mesh.vertices, box.mesh.faces, box.mesh.normals, colors=np.full((24, 3), 0.6))
    r.add_mesh("plain", plain)
    yield r
    r.release()


def test_it_is_a_closed_outward_wound_cuboid_of_the_stated_size(box):
    assert np.allclose(BOX_EXTENTS_MM, EXTENTS)
    merged = trimesh.Trimesh(box.mesh.vertices, box.mesh.faces, process=True)  # shares the corners
    assert merged.is_watertight and merged.is_winding_consistent
    assert merged.volume == pytest.approx(np.prod(EXTENTS))  # positive: the faces point outwards
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * EXTENTS / 2
    assert sorted(map(tuple, merged.vertices)) == sorted(map(tuple, corners))
    assert np.allclose(merged.face_normals, box.mesh.normals[box.mesh.faces[:, 0]])
    assert mesh_diameter(box.mesh.vertices) == pytest.approx(SPACE_DIAGONAL)


def _render(renderer, key, R, light=None):
    out = renderer.render([Instance(key, R, np.array([0.0, 0.0, 300.0]))], K, light)
    return out.instance > 0, out.rgb.astype(np.float64)


@pytest.mark.parametrize("axis", "xyz")
def test_a_half_turn_keeps_the_silhouette_but_not_the_image(renderer, axis):
    R = Rotation.from_euler("xyz", [35.0, -50.0, 20.0], degrees=True).as_matrix()
    turned = R @ Rotation.from_euler(axis, 180.0, degrees=True).as_matrix()
    mask, rgb = _render(renderer, "printed", R)
    mask_turned, rgb_turned = _render(renderer, "printed", turned)
    assert mask.sum() > 1000
    assert np.sum(mask != mask_turned) <= 0.01 * mask.sum()  # the shape cannot tell the two poses apart
    assert np.abs(rgb - rgb_turned)[mask].mean() > 30.0  # the print can
    _, plain = _render(renderer, "plain", R)  # the same box without its print looks the same turned
    _, plain_turned = _render(renderer, "plain", turned)
    assert np.abs(plain - plain_turned)[mask].mean() < 1.0


@pytest.mark.parametrize("face", range(6))
def test_each_face_shows_its_print_upright_and_unmirrored_from_outside(box, renderer, face):
    normal, right, background, accent, letter = FACES[face]
    n, u = np.asarray(normal, float), np.asarray(right, float)
    up = np.cross(n, u)
    R = np.stack([u, -up, -n])  # camera rows: image right = the face's right, image down = its down
    _, rgb = _render(renderer, "printed", R, FLAT_LIGHT)
    width_mm, height_mm = np.abs(u) @ EXTENTS, np.abs(up) @ EXTENTS
    corners = n * EXTENTS / 2 + np.array([-1, 1])[:, None] * (u * width_mm / 2 - up * height_mm / 2)
    (left, top), (right_px, bottom) = project_points(corners, K, R, np.array([0.0, 0.0, 300.0]))
    rows = np.arange(int(np.ceil(top)) + 1, int(bottom))  # pixel centres inside the face, at integers
    cols = np.arange(int(np.ceil(left)) + 1, int(right_px))
    crop = rgb[rows[:, None], cols[None, :]]
    # the print itself at 8 texels per mm, looked up where each pixel centre falls on the face
    expected = face_print(round(height_mm * 8), round(width_mm * 8), background, accent, letter)
    at_row = ((rows - top) / (bottom - top) * expected.shape[0]).astype(int)
    at_col = ((cols - left) / (right_px - left) * expected.shape[1]).astype(int)
    reference = expected[at_row[:, None], at_col[None, :]].astype(np.float64)
    assert np.abs(crop - reference).mean() < 6.0
    assert np.abs(crop - reference[::-1, ::-1]).mean() > 15.0  # the face half-turned is another image


def test_the_detector_judges_the_print_not_the_shape(box):
    shape_only = RenderMesh(box.mesh.vertices, box.mesh.faces, box.mesh.normals)
    half_turns = model_symmetries(shape_only)["symmetries_discrete"]
    assert len(half_turns) == 3  # the bare cuboid: the half turns about x, y and z
    assert model_symmetries(box.mesh) == {}


def test_synth_writes_it_textured_and_without_symmetries(tmp_path):
    tiny = dict(n_train=2, n_test=1, width=64, height=48, images_per_scene=2, progress=False)
    out = generate_dataset(tmp_path / "out", objects=["printed_box"], **tiny)
    info = read_json(out / "models" / "models_info.json")["1"]
    assert not any(key.startswith("symmetries") for key in info)
    assert info["diameter"] == pytest.approx(SPACE_DIAGONAL)
    assert [info["size_x"], info["size_y"], info["size_z"]] == pytest.approx(EXTENTS)
    header = (out / "models" / "obj_000001.ply").read_bytes().split(b"end_header")[0].decode()
    assert "comment TextureFile obj_000001.png" in header
    texture = cv2.imread(str(out / "models" / "obj_000001.png"))[..., ::-1]
    assert np.array_equal(texture, load_object_mesh("printed_box").mesh.texture)
