"""``LOSSES``, the one loss registry: each entry against the paper's formulas computed here in numpy/scipy
(eq. 10, its symmetric variant, the pilot's point loss, ablation C's log-tangent loss, the Euler variant)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import torch
from scipy.spatial.transform import Rotation

from cov2pose.pose import (
    LOSSES,
    LossOptions,
    TranslationNormalizer,
    decode_pose,
    encode_pose,
    random_rotation,
    rotation_from_6d,
    training_loss,
)

T_MIN, T_RANGE = np.array([-50.0, -40.0, 300.0]), np.array([100.0, 80.0, 200.0])
NORMALIZER = TranslationNormalizer(t_min=T_MIN, t_range=T_RANGE)


def _case(n=5, seed=0):
    """A float32 prediction (raw 6D u, v, R by Gram-Schmidt, normalised t) and a target with t in mm."""
    g = torch.Generator().manual_seed(seed)
    u, v = torch.randn(n, 3, generator=g), torch.randn(n, 3, generator=g)
    prediction = {"R": rotation_from_6d(u, v), "t": torch.rand(n, 3, generator=g), "u": u, "v": v}
    t_gt = torch.from_numpy(T_MIN + T_RANGE * np.random.default_rng(seed).random((n, 3))).float()
    return prediction, {"R": random_rotation(n, generator=g), "t": t_gt}


def _np(x):
    return x.detach().double().numpy()


def _angle(a, b):
    return Rotation.from_matrix(a.T @ b).magnitude()


def _eq10_parts(prediction, target, rotation_error):
    """Eq. 10's three terms by hand: mean rotation error, mean |t - t_gt| (normalised), mean regulariser."""
    R, R_gt, u, v = _np(prediction["R"]), _np(target["R"]), _np(prediction["u"]), _np(prediction["v"])
    t_gt = (_np(target["t"]) - T_MIN) / T_RANGE
    rotation = np.mean([rotation_error(a, b) for a, b in zip(R, R_gt, strict=True)])
    translation = np.mean(np.linalg.norm(_np(prediction["t"]) - t_gt, axis=1))
    nu, nv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
    regularizer = np.mean(np.sum(u * v, 1) ** 2 + (nu - 1) ** 2 + (nv - 1) ** 2)
    return rotation, translation, regularizer


def _assert_parts(parts, expected, rtol=2e-5):
    assert set(parts) == set(expected)
    for name, value in expected.items():
        np.testing.assert_allclose(float(parts[name].detach()), value, rtol=rtol, err_msg=name)


def test_pose_is_eq_10_on_the_normalised_translation():
    prediction, target = _case()
    rotation, translation, regularizer = _eq10_parts(prediction, target, _angle)
    parts = LOSSES["pose"](prediction, target, LossOptions(normalizer=NORMALIZER, weight=0.3))
    expected = {"rotation": rotation, "translation": translation, "regularizer": regularizer}
    _assert_parts(parts, {**expected, "loss": rotation + translation + 0.3 * regularizer})


def test_symmetric_takes_the_best_discrete_symmetry_and_ignores_the_twist_about_the_axis():
    prediction, target = _case(seed=1)
    half_turn = Rotation.from_rotvec([np.pi, 0.0, 0.0]).as_matrix()
    axis = np.array([0.0, 0.6, 0.8])

    def error(R, R_gt):  # the angle between the symmetry axis as predicted and as labelled, best symmetry
        return min(np.arccos(np.clip((R @ axis) @ (R_gt @ S @ axis), -1, 1)) for S in (np.eye(3), half_turn))

    options = LossOptions(
        normalizer=NORMALIZER,
        symmetry_rotations=torch.tensor(half_turn[None], dtype=torch.float32),
        symmetry_axis=torch.tensor(axis, dtype=torch.float32),
    )
    rotation, translation, regularizer = _eq10_parts(prediction, target, error)
    parts = LOSSES["symmetric"](prediction, target, options)
    expected = {"rotation": rotation, "translation": translation, "regularizer": regularizer}
    _assert_parts(parts, {**expected, "loss": rotation + translation + 1e-3 * regularizer}, rtol=1e-4)


@pytest.mark.parametrize("symmetric", [False, True])
def test_points_is_add_or_add_s_in_mm_over_the_diameter(symmetric):
    prediction, target = _case(seed=2)
    points = np.random.default_rng(2).normal(scale=30.0, size=(40, 3))
    R, R_gt = _np(prediction["R"]), _np(target["R"])
    t, t_gt = T_MIN + T_RANGE * _np(prediction["t"]), _np(target["t"])
    distances = []
    for b in range(len(R)):
        moved, moved_gt = points @ R[b].T + t[b], points @ R_gt[b].T + t_gt[b]
        pairwise = np.linalg.norm(moved_gt[:, None] - moved[None], axis=-1)
        distances.append(pairwise.min(1).mean() if symmetric else np.diagonal(pairwise).mean())
    *_, regularizer = _eq10_parts(prediction, target, _angle)
    options = LossOptions(
        normalizer=NORMALIZER,
        points=torch.tensor(points, dtype=torch.float32),
        diameter=90.0,
        symmetric=symmetric,
        weight=0.5,
    )
    parts = LOSSES["points"](prediction, target, options)
    distance = np.mean(distances) / 90.0
    _assert_parts(
        parts, {"points": distance, "regularizer": regularizer, "loss": distance + 0.5 * regularizer}
    )


def test_log_tangent_is_the_log_euclidean_distance_to_the_encoded_label():
    _, target = _case(n=3, seed=3)
    g = torch.Generator().manual_seed(3)
    A = torch.randn(3, 4, 4, generator=g, dtype=torch.float64)
    Z = (A @ A.mT + 0.5 * torch.eye(4, dtype=torch.float64)).requires_grad_(True)
    R, t, u, v = decode_pose(Z)
    prediction = {"R": R.float(), "t": t.float(), "u": u.float(), "v": v.float(), "spd": Z}
    t_gt = (_np(target["t"]) - T_MIN) / T_RANGE
    Z_gt = _np(encode_pose(target["R"].double(), torch.from_numpy(t_gt)))
    logs = [scipy.linalg.logm(a) - scipy.linalg.logm(b) for a, b in zip(_np(Z), Z_gt, strict=True)]
    loss = np.mean([np.sum(d.real**2) for d in logs])
    rotation, translation, _ = _eq10_parts(prediction, target, _angle)
    parts = LOSSES["log_tangent"](prediction, target, LossOptions(normalizer=NORMALIZER))
    # the label is encoded from the float32 target: a float32 rounding of t_gt, not of the loss formula
    _assert_parts(parts, {"loss": loss, "rotation": rotation, "translation": translation}, rtol=1e-5)
    # trained on the SPD output only: the decoded pose's errors are logged without a gradient
    assert parts["loss"].requires_grad and not parts["rotation"].requires_grad
    assert not parts["translation"].requires_grad


def test_pose_without_6d_is_eq_10_without_the_regulariser():
    prediction, target = _case(seed=4)
    rotation, translation, _ = _eq10_parts(prediction, target, _angle)
    parts = LOSSES["pose_without_6d"]({**prediction, "u": None, "v": None}, target, LossOptions(NORMALIZER))
    _assert_parts(parts, {"loss": rotation + translation, "rotation": rotation, "translation": translation})


def test_training_loss_refuses_an_unknown_kind_naming_the_known_ones():
    assert training_loss("pose") is LOSSES["pose"]
    with pytest.raises(ValueError, match="'geodesic'.*pose, pose_without_6d, symmetric"):
        training_loss("geodesic")
