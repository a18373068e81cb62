"""BOP AR's errors, matching and recall against closed forms and hand-computed tables."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cov2pose.metrics import bop_ar

K = np.array([[500.0, 0.0, 320.0], [0.0, 520.0, 240.0], [0.0, 0.0, 1.0]])
FLIP_Z = np.diag([-1.0, -1.0, 1.0, 1.0])  # 180 degrees about z, as a models_info 4x4 transform


def _cloud(seed: int = 0, n: int = 200) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 3)) * [40.0, 30.0, 20.0]


def _poses(n: int, seed: int = 1):
    R = Rotation.random(n, random_state=seed).as_matrix()
    t = np.random.default_rng(seed).normal(size=(n, 3)) * 30.0 + [0.0, 0.0, 700.0]
    return R, t


def _identity():
    return bop_ar.symmetry_transformations({})


def test_translation_along_x_gives_mssd_equal_to_the_shift():
    R, t = _poses(5)
    points, (sym_R, sym_t) = _cloud(), _identity()
    for d in (0.5, 7.0, 31.0):
        shifted = t + [d, 0.0, 0.0]
        assert np.allclose(bop_ar.mssd_batch(R, shifted, R, t, points, sym_R, sym_t), d, atol=1e-9)


def test_translation_along_x_gives_mspd_of_the_nearest_point():
    # x shift d at depth z moves a point's projection by fx d / z: the max is at the nearest point
    R, t = np.eye(3)[None], np.array([[10.0, -5.0, 600.0]])
    points, (sym_R, sym_t) = _cloud(2), _identity()
    d = 4.0
    expected = K[0, 0] * d / (points[:, 2] + t[0, 2]).min()
    got = bop_ar.mspd_batch(R, t + [d, 0.0, 0.0], R, t, K, points, sym_R, sym_t)
    assert got[0] == pytest.approx(expected, rel=1e-12)


def test_rotation_by_a_discrete_symmetry_costs_nothing():
    cloud = _cloud(3)
    points = np.concatenate([cloud, cloud @ FLIP_Z[:3, :3].T])  # closed under the flip
    sym_R, sym_t = bop_ar.symmetry_transformations({"symmetries_discrete": [FLIP_Z.reshape(-1).tolist()]})
    R, t = _poses(4)
    R_est = R @ FLIP_Z[:3, :3]
    assert np.allclose(bop_ar.mssd_batch(R_est, t, R, t, points, sym_R, sym_t), 0.0, atol=1e-9)
    assert np.allclose(bop_ar.mspd_batch(R_est, t, R, t, K, points, sym_R, sym_t), 0.0, atol=1e-9)
    # without the symmetry the same pose is far off
    plain = bop_ar.mssd_batch(R_est, t, R, t, points, *_identity())
    assert np.all(plain > 10.0)


def test_rotation_about_a_continuous_axis_by_a_step_costs_nothing():
    # a ring of 315 points about z through the offset: the discretised rotations map it onto itself
    offset = np.array([5.0, -3.0, 2.0])
    angles = np.arange(315) * 2 * np.pi / 315
    ring = np.stack([40 * np.cos(angles), 40 * np.sin(angles), np.zeros(315)], axis=1) + offset
    info = {"symmetries_continuous": [{"axis": [0.0, 0.0, 2.0], "offset": offset.tolist()}]}
    sym_R, sym_t = bop_ar.symmetry_transformations(info)
    R, t = _poses(3)
    turn = Rotation.from_rotvec([0.0, 0.0, 17 * 2 * np.pi / 315]).as_matrix()
    # rotation about the axis through the offset, in the model frame: x -> turn (x - o) + o
    R_est, t_est = R @ turn, t + np.einsum("nij,j->ni", R, offset - turn @ offset)
    assert np.allclose(bop_ar.mssd_batch(R_est, t_est, R, t, ring, sym_R, sym_t), 0.0, atol=1e-8)
    assert np.allclose(bop_ar.mspd_batch(R_est, t_est, R, t, K, ring, sym_R, sym_t), 0.0, atol=1e-8)


def test_continuous_symmetry_discretisation_follows_the_toolkit_rule():
    # ceil(pi / 0.01) = 315 rotations 2 pi / 315 apart: the farthest vertex moves at most 1% of the diameter
    offset = np.array([1.0, 2.0, 3.0])
    info = {
        "symmetries_continuous": [{"axis": [0.0, 1.0, 0.0], "offset": offset.tolist()}],
        "symmetries_discrete": [FLIP_Z.reshape(-1).tolist()],
    }
    sym_R, sym_t = bop_ar.symmetry_transformations(info)
    assert sym_R.shape == (2 * 315, 3, 3) and sym_t.shape == (2 * 315, 3)
    continuous = sym_R[:315]  # composed with the identity first
    step = np.arccos((np.trace(continuous[1]) - 1) / 2)
    assert step == pytest.approx(2 * np.pi / 315, rel=1e-12)
    assert np.allclose(continuous @ [0.0, 1.0, 0.0], [0.0, 1.0, 0.0])  # about the axis
    assert np.allclose(np.einsum("sij,j->si", continuous, offset) + sym_t[:315], offset)  # through the offset
    assert len(bop_ar.symmetry_transformations(info, max_sym_disc_step=0.1)[0]) == 2 * 32
    # the composition of the flip with each rotation: R_c R_d, R_c t_d + t_c (t_d = 0)
    assert np.allclose(sym_R[315 + 5], continuous[5] @ FLIP_Z[:3, :3])
    assert np.allclose(sym_t[315 + 5], sym_t[5])


def test_mssd_and_mspd_match_a_loop_over_symmetries_and_vertices():
    # the branch and bound must give the plain min over symmetries of the max over vertices
    points = _cloud(4, n=300)
    info = {"symmetries_continuous": [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}]}
    sym_R, sym_t = bop_ar.symmetry_transformations(info, max_sym_disc_step=0.05)
    R, t = _poses(6, seed=5)
    noise = Rotation.from_rotvec(np.random.default_rng(6).normal(size=(6, 3)) * 0.2).as_matrix()
    R_est, t_est = R @ noise, t + np.random.default_rng(7).normal(size=(6, 3)) * 5

    def project(x):
        x = x @ K.T
        return x[:, :2] / x[:, 2:]

    for i in range(6):
        est = points @ R_est[i].T + t_est[i]
        gts = [points @ (R[i] @ S).T + R[i] @ s + t[i] for S, s in zip(sym_R, sym_t, strict=True)]
        mssd = min(np.linalg.norm(est - g, axis=1).max() for g in gts)
        mspd = min(np.linalg.norm(project(est) - project(g), axis=1).max() for g in gts)
        assert bop_ar.mssd_batch(R_est, t_est, R, t, points, sym_R, sym_t)[i] == pytest.approx(
            mssd, rel=1e-12
        )
        got = bop_ar.mspd_batch(R_est, t_est, R, t, K, points, sym_R, sym_t)[i]
        assert got == pytest.approx(mspd, rel=1e-12)


def test_normalised_errors_scale_by_diameter_and_image_width_and_gate_far_centres():
    R, t = _poses(2)
    points, (sym_R, sym_t) = _cloud(), _identity()
    t_est = t + [[6.0, 0.0, 0.0], [200.0, 0.0, 0.0]]
    errors = bop_ar.normalised_point_errors(R, t_est, R, t, K, points, sym_R, sym_t, 120.0, 320)
    assert errors["mssd"][0] == pytest.approx(6.0 / 120.0)
    assert errors["mssd"][1] == np.inf  # centres 200 mm apart, diameter 120: the toolkit's infinity
    mspd = bop_ar.mspd_batch(R, t_est, R, t, K, points, sym_R, sym_t)
    assert np.allclose(errors["mspd"], mspd * 2.0)  # 640 / 320


def _flat_depth(value: float, size=(12, 16)) -> np.ndarray:
    depth = np.zeros(size, dtype=np.float32)
    depth[2:10, 4:12] = value
    return depth


def test_vsd_of_the_true_pose_on_its_own_depth_is_zero():
    depth = _flat_depth(500.0)
    errors = bop_ar.vsd_errors(depth, depth, depth, K, diameter=100.0)
    assert errors.shape == (10,) and np.all(errors == 0.0)


def test_vsd_counts_misaligned_pixels_per_tau_by_hand():
    K_far = np.array([[1e7, 0, 8.0], [0, 1e7, 6.0], [0, 0, 1.0]])  # distance = depth
    gt = _flat_depth(500.0)
    est = gt.copy()
    est[2:10, 8:12] = 620.0  # half of the 64 pixels 120 mm behind: 0.12 of a 1000 mm diameter
    errors = bop_ar.vsd_errors(est, gt, gt, K_far, diameter=1000.0)
    # every pixel is in the union (the far half is hidden, but counted where the truth is visible)
    assert np.allclose(errors, [0.5, 0.5] + [0.0] * 8)
    # nothing rendered for the estimate: all of the truth's pixels are unmatched
    assert np.all(bop_ar.vsd_errors(np.zeros_like(gt), gt, gt, K_far, diameter=1000.0) == 1.0)
    # missing test depth counts as visible (BOP19)
    assert np.allclose(bop_ar.vsd_errors(est, gt, np.zeros_like(gt), K_far, diameter=1000.0), errors)


def test_sphere_projection_overlap():
    t_gt = np.array([[0.0, 0.0, 1000.0]] * 2)
    t_est = np.array([[50.0, 0.0, 1000.0], [300.0, 0.0, 1000.0]])
    # centres 0.05 and 0.3 apart in normalised image coordinates; radius 100 gives 0.2
    assert bop_ar.sphere_projections_overlap(t_est, t_gt, 100.0).tolist() == [True, False]


def test_greedy_matching_table_by_hand():
    # estimates A (score 0.9) and B (0.5) against instances G1, G2
    errors = np.array([[0.10, 0.20], [0.15, 0.90]])[..., None]
    thresholds = np.array([0.05, 0.12, 0.3, 1.0])
    tp, n = bop_ar.target_true_positives(np.repeat(errors, 4, axis=2), thresholds, [0.9, 0.5], [0.8, 0.6], 2)
    # 0.05: none; 0.12: A-G1; 0.3: A-G1, B finds G1 taken and G2 too far (greedy, not optimal); 1.0: both
    assert tp.tolist() == [0, 1, 1, 2] and n == 2
    # listed in the other order, the scores still decide who matches first
    tp, _ = bop_ar.target_true_positives(
        np.repeat(errors[::-1], 4, axis=2), thresholds, [0.5, 0.9], [0.8, 0.6], 2
    )
    assert tp.tolist() == [0, 1, 1, 2]
    # one target: the more visible instance G2, the better-scored estimate A only
    tp, n = bop_ar.target_true_positives(np.repeat(errors, 4, axis=2), thresholds, [0.9, 0.5], [0.3, 0.8], 1)
    assert tp.tolist() == [0, 0, 1, 1] and n == 1
    # no estimate: a miss that still counts as a target
    tp, n = bop_ar.target_true_positives(np.zeros((0, 1, 4)), thresholds, [], [0.5], 1)
    assert tp.tolist() == [0, 0, 0, 0] and n == 1


def test_recall_and_average_recall_by_hand():
    # three targets (one with two instances), two settings: recalls 2/4 and 4/4, AR 0.75
    tp = np.array([[1, 1], [0, 1], [1, 2]])
    targets = np.array([1, 1, 2])
    assert bop_ar.recall_per_setting(tp, targets).tolist() == [0.5, 1.0]
    assert bop_ar.average_recall(tp, targets) == 0.75
    assert bop_ar.average_recall(np.zeros((0, 2)), np.zeros(0)) == 0.0


def test_thresholds_are_the_bop19_ones():
    assert np.allclose(bop_ar.MSSD_THRESHOLDS, np.linspace(0.05, 0.5, 10))
    assert np.allclose(bop_ar.MSPD_THRESHOLDS, np.linspace(5, 50, 10))
    assert np.allclose(bop_ar.VSD_TAUS, np.linspace(0.05, 0.5, 10)) and bop_ar.VSD_DELTA_MM == 15.0
    assert bop_ar.VSD_SETTING_THRESHOLDS.shape == (100,)
    assert bop_ar.vsd_settings(np.arange(10.0)).reshape(10, 10)[3].tolist() == [3.0] * 10


def test_bad_symmetries_and_intrinsics_are_refused():
    R, t = _poses(2)
    with pytest.raises(ValueError, match="sym_R, sym_t"):
        bop_ar.mssd_batch(R, t, R, t, _cloud(), np.zeros((0, 3, 3)), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="K: expected"):
        bop_ar.mspd_batch(R, t, R, t, np.eye(4), _cloud(), *_identity())
