"""pose/rotation.py against roma (a second, differentiable implementation): values and gradients of the 6D
map, the geodesic distance, axis-angle and quaternion conversions (scipy checks the values elsewhere)."""

from __future__ import annotations

import roma
import torch

from cov2pose.pose import (
    geodesic_distance,
    quaternion_to_rotation,
    random_rotation,
    rotation_from_6d,
    rotation_from_axis_angle,
    rotation_to_axis_angle,
    rotation_to_quaternion,
)

TOL = {"rtol": 1e-10, "atol": 1e-12}


def _generator(seed):
    return torch.Generator().manual_seed(seed)


def _gradients(fn, inputs, seed=9):
    """d<G, fn(*inputs)>/d inputs for a fixed random G."""
    inputs = [x.clone().requires_grad_(True) for x in inputs]
    out = fn(*inputs)
    weights = torch.randn(out.shape, generator=_generator(seed), dtype=out.dtype)
    return out.detach(), torch.autograd.grad((out * weights).sum(), inputs)


def _assert_same(ours, theirs, inputs):
    value, grads = _gradients(ours, inputs)
    value_ref, grads_ref = _gradients(theirs, inputs)
    torch.testing.assert_close(value, value_ref, **TOL)
    for grad, grad_ref in zip(grads, grads_ref, strict=True):
        torch.testing.assert_close(grad, grad_ref, **TOL)


def test_rotation_from_6d_is_roma_special_gramschmidt():
    g = _generator(0)
    u, v = (
        torch.randn(8, 3, generator=g, dtype=torch.float64),
        torch.randn(8, 3, generator=g, dtype=torch.float64),
    )
    _assert_same(rotation_from_6d, lambda a, b: roma.special_gramschmidt(torch.stack((a, b), dim=-1)), [u, v])


def _rotvecs(n, seed, low=0.2, high=3.0):
    """Rotation vectors with angles from low to high (below pi: no antipodal ambiguity)."""
    directions = torch.randn(n, 3, generator=_generator(seed), dtype=torch.float64)
    angles = torch.linspace(low, high, n, dtype=torch.float64)[:, None]
    return torch.nn.functional.normalize(directions, dim=-1) * angles


def test_geodesic_distance_is_romas_away_from_zero_and_pi():
    # gradients compared along the manifold (through rotation vectors): off SO(3) the two formulas differ
    a, b = _rotvecs(16, seed=1), _rotvecs(16, seed=5, high=2.9)
    angles = roma.rotmat_geodesic_distance(roma.rotvec_to_rotmat(a), roma.rotvec_to_rotmat(b))
    assert 0.05 < float(angles.min()) and float(angles.max()) < torch.pi - 0.05

    def on_rotvecs(distance):
        return lambda x, y: distance(roma.rotvec_to_rotmat(x), roma.rotvec_to_rotmat(y))

    _assert_same(on_rotvecs(geodesic_distance), on_rotvecs(roma.rotmat_geodesic_distance), [a, b])


def test_axis_angle_both_ways_is_romas():
    rotvec = _rotvecs(10, seed=2)
    _assert_same(rotation_from_axis_angle, roma.rotvec_to_rotmat, [rotvec])
    R = roma.rotvec_to_rotmat(rotvec)
    torch.testing.assert_close(rotation_to_axis_angle(R), roma.rotmat_to_rotvec(R), **TOL)


def test_quaternions_both_ways_are_romas_scalar_first():
    R = random_rotation(12, generator=_generator(3), dtype=torch.float64)
    ours = rotation_to_quaternion(R)
    theirs = roma.quat_xyzw_to_wxyz(roma.rotmat_to_unitquat(R))
    sign = torch.sign((ours * theirs).sum(-1, keepdim=True))  # q and -q are one rotation
    torch.testing.assert_close(ours, sign * theirs, **TOL)
    # ours normalises its input, roma's assumes a unit one: give both a normalised input, so that only the
    # gradient along the unit sphere (the one the map defines) is compared
    q = torch.randn(12, 4, generator=_generator(4), dtype=torch.float64)
    unit = torch.nn.functional.normalize
    _assert_same(
        lambda w: quaternion_to_rotation(unit(w, dim=-1)),
        lambda w: roma.unitquat_to_rotmat(roma.quat_wxyz_to_xyzw(unit(w, dim=-1))),
        [q],
    )
