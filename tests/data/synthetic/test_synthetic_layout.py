"""View-sphere rotations and target placement, against closed-form expectations."""

from __future__ import annotations

import numpy as np
import pytest

from cov2pose.data.synthetic.layout import SceneConfig, place_targets, rotation_from_view
from cov2pose.render import default_intrinsics, project_points


@pytest.mark.parametrize("elevation", [-60.0, 0.0, 30.0, 80.0])
@pytest.mark.parametrize("azimuth", [0.0, 100.0, 250.0])
def test_camera_sits_on_the_view_sphere_with_object_z_up_in_the_image(elevation, azimuth):
    el, az = np.radians(elevation), np.radians(azimuth)
    R = rotation_from_view(el, az, 0.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0
    # camera centre in object coordinates, for an object 500 mm in front of the camera
    t = np.array([0.0, 0.0, 500.0])
    centre = -R.T @ t
    direction = [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
    np.testing.assert_allclose(centre / np.linalg.norm(centre), direction, atol=1e-12)
    K = default_intrinsics(640, 480)
    origin, top = project_points(np.array([[0, 0, 0], [0, 0, 50.0]]), K, R, t)
    assert top[1] < origin[1] - 1  # +z goes up the image (smaller row)
    assert abs(top[0] - origin[0]) < 1e-6  # and straight up
    rolled = rotation_from_view(el, az, np.radians(90))
    _, top_rolled = project_points(np.array([[0, 0, 0], [0, 0, 50.0]]), K, rolled, t)
    assert abs(top_rolled[1] - origin[1]) < 1e-6  # a quarter turn about the ray lays it sideways


def test_targets_stay_inside_the_image_at_the_requested_size():
    rng = np.random.default_rng(0)
    width, height = 320, 240
    K = default_intrinsics(width, height)
    config = SceneConfig(apparent_size=(0.3, 0.4), max_target_overlap=0.0)
    centers = [np.zeros(3), np.array([5.0, 0, 0]), np.array([0, -3.0, 2.0])]
    radii = [50.0, 60.0, 40.0]
    sphere = rng.normal(size=(500, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    for _ in range(20):
        placements = place_targets(rng, centers, radii, K, width, height, config)
        assert [p.index for p in placements] == [0, 1, 2]
        for p in placements:
            points = centers[p.index] + radii[p.index] * sphere  # the bounding sphere's surface
            uv = project_points(points, K, p.R, p.t)
            assert uv.min() >= 0 and uv[:, 0].max() <= width - 1 and uv[:, 1].max() <= height - 1
            np.testing.assert_allclose(project_points(centers[p.index][None], K, p.R, p.t)[0], p.pixel)
            diameter_px = np.ptp(uv, axis=0).max()
            assert diameter_px <= 1.2 * 0.4 * height + 2 and diameter_px >= 0.3 * 0.85**3 * height
