from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from cov2pose.pose import (
    add_distances,
    geodesic_distance,
    random_rotation,
    rotation_from_axis_angle,
    symmetric_geodesic_distance,
)


def box_points(dtype):
    """Corners and face centres of a 2x4x6 box: symmetric under 180 degree turns about x, y, z."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-2, 2) for z in (-3, 3)], dtype=np.float64)
    faces = np.array([[1, 0, 0], [-1, 0, 0], [0, 2, 0], [0, -2, 0], [0, 0, 3], [0, 0, -3]], dtype=np.float64)
    return torch.as_tensor(np.concatenate([corners, faces]), dtype=dtype)


def box_symmetries(dtype):
    axes = torch.eye(3, dtype=torch.float64)
    return rotation_from_axis_angle(math.pi * axes).to(dtype)  # (3, 3, 3)


def brute_force_add(R, t, R_gt, t_gt, pts, symmetric):
    R, t, R_gt, t_gt, pts = (x.double().numpy() for x in (R, t, R_gt, t_gt, pts))
    vals = []
    for b in range(len(R)):
        pred = pts @ R[b].T + t[b]
        gt = pts @ R_gt[b].T + t_gt[b]
        if symmetric:
            vals.append(np.mean([min(np.linalg.norm(g - p) for p in pred) for g in gt]))
        else:
            vals.append(np.mean([np.linalg.norm(g - p) for g, p in zip(gt, pred, strict=True)]))
    return float(np.mean(vals))


@pytest.mark.parametrize("symmetric", [False, True])
def test_add_distances_against_brute_force(dtype, symmetric):
    g = torch.Generator().manual_seed(0)
    R, R_gt = random_rotation(2, 4, generator=g, dtype=dtype)
    t, t_gt = torch.randn(2, 4, 3, generator=g, dtype=torch.float64).to(dtype)
    pts = box_points(dtype)
    got = add_distances(R, t, R_gt, t_gt, pts, symmetric=symmetric).mean()
    expected = brute_force_add(R, t, R_gt, t_gt, pts, symmetric)
    np.testing.assert_allclose(float(got), expected, rtol=1e-5 if dtype == torch.float32 else 1e-12)


def test_add_s_zero_for_symmetry_element_but_add_is_not():
    g = torch.Generator().manual_seed(1)
    R_gt = random_rotation(3, generator=g, dtype=torch.float64)
    t_gt = torch.randn(3, 3, generator=g, dtype=torch.float64)
    R = R_gt @ box_symmetries(torch.float64)  # each batch element flipped about a different axis
    pts = box_points(torch.float64)
    assert float(add_distances(R, t_gt, R_gt, t_gt, pts, symmetric=True).mean()) < 1e-12
    assert float(add_distances(R, t_gt, R_gt, t_gt, pts, symmetric=False).mean()) > 1.0


def test_add_distances_per_sample_points_and_finite_gradient_at_zero():
    g = torch.Generator().manual_seed(2)
    R_gt = random_rotation(2, generator=g, dtype=torch.float64)
    t_gt = torch.randn(2, 3, generator=g, dtype=torch.float64)
    pts = torch.randn(2, 10, 3, generator=g, dtype=torch.float64)
    for symmetric in (False, True):
        R = R_gt.clone().requires_grad_(True)
        t = t_gt.clone().requires_grad_(True)
        loss = add_distances(R, t, R_gt, t_gt, pts, symmetric=symmetric).mean()
        loss.backward()
        assert float(loss.detach()) < 1e-12
        assert torch.isfinite(R.grad).all() and torch.isfinite(t.grad).all()


def test_symmetric_geodesic_distance_mean_against_brute_force(dtype):
    g = torch.Generator().manual_seed(3)
    R = random_rotation(6, generator=g, dtype=dtype)
    R_gt = random_rotation(6, generator=g, dtype=dtype)
    syms = box_symmetries(dtype)
    got = symmetric_geodesic_distance(R, R_gt, syms).mean()
    Rn, Rg, Sn = R.double().numpy(), R_gt.double().numpy(), syms.double().numpy()
    cands = [np.eye(3)] + list(Sn)
    expected = np.mean(
        [min(Rotation.from_matrix(Rn[b].T @ Rg[b] @ s).magnitude() for s in cands) for b in range(6)]
    )
    np.testing.assert_allclose(float(got), expected, rtol=1e-4 if dtype == torch.float32 else 1e-12)
    assert float(got) <= float(geodesic_distance(R, R_gt).mean()) + 1e-6


def test_symmetric_geodesic_distance_mean_zero_for_symmetry_element_and_finite_gradient():
    g = torch.Generator().manual_seed(4)
    R_gt = random_rotation(3, generator=g, dtype=torch.float64)
    syms = box_symmetries(torch.float64)
    R = (R_gt @ syms).requires_grad_(True)
    loss = symmetric_geodesic_distance(R, R_gt, syms).mean()
    loss.backward()
    assert float(loss.detach()) < 1e-7
    assert torch.isfinite(R.grad).all()
    # without the symmetry set it is the plain geodesic distance: pi for a half turn
    plain = symmetric_geodesic_distance(R.detach(), R_gt, torch.empty(0, 3, 3, dtype=torch.float64)).mean()
    torch.testing.assert_close(plain, torch.tensor(math.pi, dtype=torch.float64), atol=1e-7, rtol=0)


def test_symmetry_losses_bad_shapes():
    R = torch.eye(3).expand(2, 3, 3)
    t = torch.zeros(2, 3)
    with pytest.raises(ValueError, match=r"\(K, 3, 3\)"):
        symmetric_geodesic_distance(R, R, torch.eye(3)).mean()
    with pytest.raises(ValueError, match=r"\(\.\.\., P, 3\)"):
        add_distances(R, t, R, t, torch.zeros(3)).mean()
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        add_distances(R, t, R, t, torch.zeros(5, 2)).mean()


def _about_z(angles: torch.Tensor) -> torch.Tensor:
    axes = torch.zeros(len(angles), 3, dtype=angles.dtype)
    axes[:, 2] = angles
    return rotation_from_axis_angle(axes)


@pytest.mark.parametrize("with_flip", [False, True])
def test_continuous_symmetry_error_is_the_minimum_over_all_turns_about_the_axis(with_flip):
    """Against brute force: the smallest geodesic distance to R_gt Rz(theta) (S) over 7200 angles."""
    torch.manual_seed(0)
    R = random_rotation(16, dtype=torch.float64)
    R_gt = random_rotation(16, dtype=torch.float64)
    flip = rotation_from_axis_angle(torch.tensor([[math.pi, 0.0, 0.0]], dtype=torch.float64))
    discrete = flip if with_flip else None
    got = symmetric_geodesic_distance(R, R_gt, discrete, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
    turns = _about_z(torch.linspace(0, 2 * math.pi, 7201, dtype=torch.float64)[:-1])
    group = torch.cat([turns, turns @ flip]) if with_flip else turns
    brute = geodesic_distance(R[:, None], R_gt[:, None] @ group).min(dim=-1).values
    assert (got <= brute + 1e-9).all()
    torch.testing.assert_close(got, brute, rtol=0, atol=math.pi / 7200)  # half the angle step


def test_continuous_symmetry_error_ignores_the_twist_and_has_a_finite_gradient(dtype):
    R_gt = random_rotation(4, dtype=dtype)
    R = (R_gt @ _about_z(torch.tensor([0.3, -2.0, 3.1, 0.0], dtype=dtype))).requires_grad_(True)
    error = symmetric_geodesic_distance(R, R_gt, axis=torch.tensor([0.0, 0.0, 1.0], dtype=dtype))
    torch.testing.assert_close(error, torch.zeros(4, dtype=dtype), rtol=0, atol=1e-3)
    error.sum().backward()
    assert torch.isfinite(R.grad).all()


def test_without_symmetries_it_is_the_geodesic_distance(dtype):
    R, R_gt = random_rotation(8, dtype=dtype), random_rotation(8, dtype=dtype)
    torch.testing.assert_close(symmetric_geodesic_distance(R, R_gt), geodesic_distance(R, R_gt))
