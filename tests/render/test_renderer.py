"""The renderer against closed-form projections: pixel convention, depth, ids, silhouettes, textures."""

from __future__ import annotations

import numpy as np
import pytest

from cov2pose.render import (
    Instance,
    Light,
    Renderer,
    RenderMesh,
    opencv_to_gl_projection,
    project_points,
    validate_intrinsics,
)

W, H = 96, 72
K = np.array([[80.0, 0.0, 45.3], [0.0, 84.0, 33.7], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def renderer():
    r = Renderer(W, H, near=1.0, far=5000.0)
    yield r
    r.release()


def quad_mesh(u0, v0, u1, v1, z, K=K, uv=False, texture=None) -> RenderMesh:
    """A fronto-parallel rectangle at depth z whose corners project to pixel (u0, v0) .. (u1, v1)."""
    corners_px = np.array([[u0, v0, 1.0], [u1, v0, 1.0], [u1, v1, 1.0], [u0, v1, 1.0]])
    vertices = (np.linalg.inv(K) @ corners_px.T).T * z
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    normals = np.tile([0.0, 0.0, -1.0], (4, 1))
    # OBJ / OpenGL texture convention: v = 1 at the top of the texture image.
    uvs = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]) if uv else None
    return RenderMesh(vertices, faces, normals, uv=uvs, texture=texture)


IDENTITY = np.eye(3)
ZERO = np.zeros(3)


def test_projection_matrix_reproduces_K_with_pixel_centres_at_integers():
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(-300, 300, 50), rng.uniform(-200, 200, 50), rng.uniform(200, 3000, 50)])
    P = opencv_to_gl_projection(K, W, H, 1.0, 5000.0)
    clip = np.column_stack([x, np.ones(50)]) @ P.T
    ndc = clip[:, :3] / clip[:, 3:]
    # OpenGL: window coordinate = (ndc + 1) / 2 * size; pixel (c, r) is sampled at window (c + .5, r + .5).
    u = (ndc[:, 0] + 1) / 2 * W - 0.5
    v = (ndc[:, 1] + 1) / 2 * H - 0.5
    expected = project_points(x, K, IDENTITY, ZERO)
    np.testing.assert_allclose(np.column_stack([u, v]), expected, atol=1e-9)
    np.testing.assert_allclose(ndc[:, 2], (5001 / 4999) - 2 * 5000 / 4999 / x[:, 2], atol=1e-9)


@pytest.mark.parametrize(
    "box",
    [(10.3, 20.2, 14.7, 23.9), (40.0 - 1.25, 30.0 - 1.25, 40.0 + 1.25, 30.0 + 1.25), (0.6, 0.6, 3.4, 2.4)],
)
def test_rasterised_rectangle_covers_exactly_the_pixel_centres_inside_it(renderer, box):
    u0, v0, u1, v1 = box
    renderer.add_mesh("quad", quad_mesh(u0, v0, u1, v1, z=500.0))
    out = renderer.render([Instance("quad", IDENTITY, ZERO)], K)
    cols, rows = np.arange(W), np.arange(H)
    expected = ((rows[:, None] > v0) & (rows[:, None] < v1)) & ((cols[None, :] > u0) & (cols[None, :] < u1))
    np.testing.assert_array_equal(out.instance > 0, expected)


def test_known_point_lands_on_its_pixel_through_a_rotation_and_translation(renderer):
    # A tiny square around model point X; after (R, t) it must light exactly the pixel K (R X + t) names.
    rng = np.random.default_rng(1)
    angle = 0.4
    R = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    t = np.array([20.0, -15.0, 600.0])
    for _ in range(8):
        pixel = np.array([rng.integers(3, W - 3), rng.integers(3, H - 3)])
        u, v = pixel + rng.uniform(-0.15, 0.15, 2)
        z = rng.uniform(300, 900)
        X = R.T @ (z * np.linalg.inv(K) @ [u, v, 1.0] - t)
        np.testing.assert_allclose(project_points(X[None], K, R, t)[0], [u, v], atol=1e-9)
        quad = quad_mesh(u - 0.3, v - 0.3, u + 0.3, v + 0.3, z)
        quad.vertices = (quad.vertices - t) @ R  # the square in the model frame: R^T (x_cam - t)
        renderer.add_mesh("dot", quad)
        out = renderer.render([Instance("dot", R, t)], K)
        np.testing.assert_array_equal(np.argwhere(out.instance > 0), [[pixel[1], pixel[0]]])


def test_depth_is_the_camera_z_and_ids_follow_the_nearest_surface(renderer):
    renderer.add_mesh("near", quad_mesh(10, 10, 50, 40, z=400.0))
    renderer.add_mesh("far", quad_mesh(30, 20, 80, 60, z=900.0))
    out = renderer.render([Instance("far", IDENTITY, ZERO), Instance("near", IDENTITY, ZERO)], K)
    assert out.instance[25, 20] == 2 and out.instance[30, 40] == 2  # "near" (index 1) wins the overlap
    assert out.instance[50, 70] == 1
    assert out.instance[5, 5] == 0
    np.testing.assert_allclose(out.depth[out.instance == 2], 400.0, rtol=1e-5)
    np.testing.assert_allclose(out.depth[out.instance == 1], 900.0, rtol=1e-5)
    assert np.all(out.depth[out.instance == 0] == 0)
    silhouettes = renderer.render_silhouettes(
        [Instance("far", IDENTITY, ZERO), Instance("near", IDENTITY, ZERO)], K
    )
    alone = renderer.render([Instance("far", IDENTITY, ZERO)], K)
    np.testing.assert_array_equal(silhouettes[0], alone.instance > 0)  # occluded part included
    np.testing.assert_array_equal(silhouettes[1], out.instance == 2)


def test_more_than_four_silhouettes_use_several_passes(renderer):
    instances = []
    for i in range(6):
        renderer.add_mesh(f"s{i}", quad_mesh(5 + 14 * i, 10, 15 + 14 * i, 50, z=300.0 + 10 * i))
        instances.append(Instance(f"s{i}", IDENTITY, ZERO))
    masks = renderer.render_silhouettes(instances, K)
    out = renderer.render(instances, K)
    for i, mask in enumerate(masks):
        np.testing.assert_array_equal(mask, out.instance == i + 1)


def test_texture_top_row_appears_at_the_top_and_light_scales_colour(renderer):
    texture = np.zeros((8, 8, 3), np.uint8)
    texture[:4] = (255, 0, 0)  # top half red
    texture[4:] = (0, 0, 255)  # bottom half blue
    renderer.add_mesh("tex", quad_mesh(10, 10, 60, 60, z=500.0, uv=True, texture=texture))
    light = Light(direction=(0, 0, -1), ambient=0.0, diffuse=1.0)
    out = renderer.render([Instance("tex", IDENTITY, ZERO)], K, light)
    top, bottom = out.rgb[20, 35], out.rgb[50, 35]
    assert top[0] > 200 and top[2] < 30, top
    assert bottom[2] > 200 and bottom[0] < 30, bottom
    dim = renderer.render([Instance("tex", IDENTITY, ZERO)], K, Light((0, 0, -1), ambient=0.5, diffuse=0.0))
    assert abs(int(dim.rgb[20, 35, 0]) - 128) <= 2


def test_tint_and_vertex_colours_multiply(renderer):
    quad = quad_mesh(10, 10, 60, 60, z=500.0)
    quad.colors = np.tile([0.5, 1.0, 1.0], (4, 1))
    renderer.add_mesh("col", quad)
    out = renderer.render(
        [Instance("col", IDENTITY, ZERO, tint=(1.0, 0.5, 1.0))], K, Light((0, 0, -1), 1.0, 0.0)
    )
    np.testing.assert_allclose(out.rgb[30, 30], [128, 128, 255], atol=2)


@pytest.mark.parametrize(
    "bad_K, match",
    [
        (np.eye(2), "3x3"),
        (np.array([[-80.0, 0, 45], [0, 84, 33], [0, 0, 1]]), "positive focal"),
        (np.array([[80.0, 0, 45], [0, 84, 33], [0, 0, 2]]), "last row"),
        (np.array([[80.0, 0, 450], [0, 84, 33], [0, 0, 1]]), "outside"),
        (np.array([[np.nan, 0, 45], [0, 84, 33], [0, 0, 1]]), "finite"),
    ],
)
def test_invalid_intrinsics_are_refused(bad_K, match):
    with pytest.raises(ValueError, match=match):
        validate_intrinsics(bad_K, W, H)


@pytest.mark.parametrize("size", [(0, 10), (10, -1), (10.5, 10), (True, 10)])
def test_invalid_image_size_is_refused(size):
    with pytest.raises(ValueError, match="width|height"):
        validate_intrinsics(K, *size)


def test_bad_meshes_and_unknown_keys_are_refused(renderer):
    quad = quad_mesh(0, 0, 5, 5, 100.0)
    with pytest.raises(ValueError, match="face"):
        renderer.add_mesh("bad", RenderMesh(quad.vertices, np.zeros((0, 3), int), quad.normals))
    with pytest.raises(ValueError, match="outside"):
        renderer.add_mesh("bad", RenderMesh(quad.vertices, np.array([[0, 1, 7]]), quad.normals))
    with pytest.raises(KeyError, match="nothing"):
        renderer.render([Instance("nothing", IDENTITY, ZERO)], K)
