from __future__ import annotations

import numpy as np
import pytest

from cov2pose import viz
from cov2pose.render import project_points

K = np.array([[500.0, 0.0, 160.0], [0.0, 500.0, 120.0], [0.0, 0.0, 1.0]])


def test_box_edges_are_the_twelve_unit_cube_edges():
    corners = viz.box_corners([0, 0, 0], [1, 1, 1])
    lengths = [np.linalg.norm(corners[a] - corners[b]) for a, b in viz.BOX_EDGES]
    assert len(viz.BOX_EDGES) == 12 and len(set(viz.BOX_EDGES)) == 12
    np.testing.assert_allclose(lengths, 1.0)
    assert {tuple(c) for c in corners} == {(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)}


def test_corners_from_points_and_models_info_agree():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-30, 50, size=(200, 3))
    lo, hi = pts.min(0), pts.max(0)
    info = {
        "min_x": lo[0],
        "min_y": lo[1],
        "min_z": lo[2],
        "size_x": hi[0] - lo[0],
        "size_y": hi[1] - lo[1],
        "size_z": hi[2] - lo[2],
    }
    np.testing.assert_allclose(viz.box_corners_from_points(pts), viz.box_corners_from_models_info(info))


def test_projection_matches_the_pinhole_closed_form():
    corners = viz.box_corners([-20, -10, -5], [20, 10, 5])
    R, t = np.eye(3), np.array([5.0, -3.0, 400.0])
    px = project_points(corners, K, R, t)
    cam = corners + t
    expected = np.stack([500 * cam[:, 0] / cam[:, 2] + 160, 500 * cam[:, 1] / cam[:, 2] + 120], axis=1)
    np.testing.assert_allclose(px, expected, rtol=1e-12)


def _rotation_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.mark.parametrize("angle", [0.0, 0.4])
def test_draw_box_colours_the_projected_corners_and_edges_only(angle):
    corners = viz.box_corners([-40, -30, -20], [40, 30, 20])
    R, t = _rotation_z(angle), np.array([0.0, 0.0, 500.0])
    image = np.zeros((240, 320, 3), np.uint8)
    px = project_points(corners, K, R, t)
    viz.draw_box(image, px, viz.BLUE, thickness=1)
    for u, v in px:  # every corner pixel is drawn, in blue
        pixel = image[int(round(v)), int(round(u))]
        assert pixel[2] > 100 and pixel[0] == 0 and pixel[1] == 0
    for a, b in viz.BOX_EDGES:  # so is the middle of every edge
        u, v = (px[a] + px[b]) / 2
        assert image[int(round(v)), int(round(u)), 2] > 100
    # the object's centre projects inside both faces but onto no edge: it stays black
    assert image[120, 160].sum() == 0
    assert image[5, 5].sum() == 0
    assert image.sum() > 0


def test_prediction_blue_ground_truth_green():
    corners = viz.box_corners([-40, -30, -20], [40, 30, 20])
    image = np.zeros((240, 320, 3), np.uint8)
    t_gt, t_pred = np.array([-60.0, 0.0, 500.0]), np.array([60.0, 0.0, 500.0])
    out = viz.draw_pose_boxes(
        image, K, corners, [(np.eye(3), t_gt, viz.GREEN), (np.eye(3), t_pred, viz.BLUE)], 1
    )
    assert image.sum() == 0  # the input is not modified
    u_gt, v_gt = project_points(corners, K, np.eye(3), t_gt)[0]
    u_pr, v_pr = project_points(corners, K, np.eye(3), t_pred)[0]
    assert tuple(out[int(round(v_gt)), int(round(u_gt))])[1] > 100
    assert out[int(round(v_gt)), int(round(u_gt)), 2] == 0
    assert out[int(round(v_pr)), int(round(u_pr)), 2] > 100
    assert out[int(round(v_pr)), int(round(u_pr)), 1] == 0


def test_corner_behind_the_camera_is_skipped_not_drawn_wrongly():
    corners = viz.box_corners([-40, -30, -600], [40, 30, 20])
    image = np.zeros((240, 320, 3), np.uint8)
    px = project_points(corners, K, np.eye(3), np.array([0.0, 0.0, 500.0]))
    assert np.isnan(px).any()
    viz.draw_box(image, px, viz.BLUE)
    assert image.sum() > 0  # edges between visible corners are still drawn


def test_bad_image_is_refused_with_its_shape():
    with pytest.raises(ValueError, match="RGB uint8"):
        viz.draw_box(np.zeros((10, 10), np.uint8), np.zeros((8, 2)))
    with pytest.raises(ValueError, match=r"\(8, 2\)"):
        viz.draw_box(np.zeros((10, 10, 3), np.uint8), np.zeros((4, 2)))


def test_save_pose_visualisation_writes_png(tmp_path):
    from PIL import Image

    corners = viz.box_corners([-40, -30, -20], [40, 30, 20])
    image = np.full((240, 320, 3), 128, np.uint8)
    path = tmp_path / "vis.png"
    t = np.array([0.0, 0.0, 500.0])
    viz.save_pose_visualisation(path, image, K, corners, np.eye(3), t, np.eye(3), t + 20, label="obj 1")
    read = np.asarray(Image.open(path))
    assert read.shape == (240, 320, 3)
    assert (read[..., 1] > 200).any() and (read[..., 2] > 200).any()
