from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from cov2pose.data.bop import symmetric_obj_ids
from cov2pose.metrics import (
    add,
    add_batch,
    add_s_correct,
    add_s_correct_batch,
    add_s_error,
    adi,
    adi_batch,
    is_pose_correct,
)


def _cloud(n=300, seed=0):
    return np.random.default_rng(seed).normal(0, 30, (n, 3))


def _ring(n=72, radius=50.0):
    a = np.arange(n) * 2 * np.pi / n
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)], 1)


def _rz(angle):
    return Rotation.from_rotvec([0, 0, angle]).as_matrix()


def test_pure_translation_add_is_the_translation_length():
    pts = _cloud()
    R = Rotation.random(random_state=1).as_matrix()
    t = np.array([10.0, -5.0, 700.0])
    dt = np.array([3.0, 4.0, 12.0])
    assert add(R, t + dt, R, t, pts) == pytest.approx(13.0)
    assert add(R, (t + dt).reshape(3, 1), R, t.reshape(3, 1), pts) == pytest.approx(13.0)


def test_add_and_adi_match_brute_force():
    pts = _cloud(200)
    rng = np.random.default_rng(2)
    for k in range(5):
        R_est, R_gt = Rotation.random(2, random_state=k).as_matrix()
        t_est, t_gt = rng.normal(0, 20, 3), rng.normal(0, 20, 3)
        moved_est, moved_gt = pts @ R_est.T + t_est, pts @ R_gt.T + t_gt
        brute_add = np.mean([np.linalg.norm(a - b) for a, b in zip(moved_est, moved_gt, strict=True)])
        brute_adi = cdist(moved_gt, moved_est).min(axis=1).mean()
        assert add(R_est, t_est, R_gt, t_gt, pts) == pytest.approx(brute_add, rel=1e-12)
        assert adi(R_est, t_est, R_gt, t_gt, pts) == pytest.approx(brute_adi, rel=1e-12)
        assert adi(R_est, t_est, R_gt, t_gt, pts) <= add(R_est, t_est, R_gt, t_gt, pts)


def test_batched_forms_equal_the_single_ones():
    pts = _cloud(150)
    R_est = Rotation.random(6, random_state=3).as_matrix()
    R_gt = Rotation.random(6, random_state=4).as_matrix()
    t_est, t_gt = np.random.default_rng(5).normal(0, 20, (2, 6, 3))
    single_add = [add(R_est[i], t_est[i], R_gt[i], t_gt[i], pts) for i in range(6)]
    single_adi = [adi(R_est[i], t_est[i], R_gt[i], t_gt[i], pts) for i in range(6)]
    np.testing.assert_allclose(add_batch(R_est, t_est, R_gt, t_gt, pts), single_add, rtol=1e-12)
    np.testing.assert_allclose(adi_batch(R_est, t_est, R_gt, t_gt, pts), single_adi, rtol=1e-10)


def test_ring_turned_about_its_axis_has_zero_adi_but_large_add():
    ring = _ring()
    step = 2 * np.pi / 72
    t = np.array([0.0, 0.0, 500.0])
    R_gt = Rotation.random(random_state=7).as_matrix()
    R_est = R_gt @ _rz(5 * step)  # a symmetry of the sampled ring
    assert adi(R_est, t, R_gt, t, ring) == pytest.approx(0.0, abs=1e-9)
    assert add(R_est, t, R_gt, t, ring) == pytest.approx(2 * 50 * np.sin(5 * step / 2), rel=1e-9)  # chord
    # any angle: ADI is at most half the chord between neighbouring samples
    R_est = R_gt @ _rz(0.37)
    assert adi(R_est, t, R_gt, t, ring) <= 50 * np.sin(step / 2) + 1e-9


def test_add_s_uses_adi_only_for_symmetric_objects():
    ring = _ring()
    t = np.array([0.0, 0.0, 500.0])
    R_gt = np.eye(3)
    R_est = _rz(np.pi / 2)
    diameter = 100.0
    assert add_s_error(R_est, t, R_gt, t, ring, symmetric=True) == pytest.approx(0.0, abs=1e-9)
    assert add_s_correct(R_est, t, R_gt, t, ring, diameter, symmetric=True)
    assert not add_s_correct(R_est, t, R_gt, t, ring, diameter, symmetric=False)
    R_b = np.stack([R_est, R_gt])
    t_b = np.stack([t, t + [0, 0, 20]])
    np.testing.assert_array_equal(
        add_s_correct_batch(
            R_b, t_b, np.stack([R_gt] * 2), np.stack([t] * 2), ring, diameter, symmetric=False
        ),
        [False, False],
    )
    np.testing.assert_array_equal(
        add_s_correct_batch(
            R_b, t_b, np.stack([R_gt] * 2), np.stack([t] * 2), ring, diameter, symmetric=True
        ),
        [True, False],
    )


def test_correctness_threshold_is_strict_at_ten_percent():
    np.testing.assert_array_equal(is_pose_correct([9.999, 10.0, 10.001], 100.0), [True, False, False])
    assert is_pose_correct(4.0, 100.0, threshold=0.05)
    with pytest.raises(ValueError, match="diameter"):
        is_pose_correct([1.0], 0.0)
    with pytest.raises(ValueError, match="NaN"):
        is_pose_correct([np.nan], 10.0)


def test_symmetric_ids_lists_and_models_info():
    assert symmetric_obj_ids("lm") == {3, 7, 10, 11}
    assert symmetric_obj_ids("lmo") == {10, 11}
    assert symmetric_obj_ids("ycbv") == {1, 13, 14, 16, 18, 19, 20, 21}
    info = {
        1: {"diameter": 5.0},
        2: {"diameter": 5.0, "symmetries_continuous": [{"axis": [0, 0, 1]}]},
        3: {"diameter": 5.0, "symmetries_discrete": [list(np.eye(4).ravel())]},
    }
    assert symmetric_obj_ids("synthetic", models_info=info) == {2, 3}
    with pytest.raises(ValueError, match="models_info"):
        symmetric_obj_ids("synthetic")


def test_bad_inputs_are_rejected():
    pts = _cloud(10)
    with pytest.raises(ValueError, match="R_est"):
        add(np.eye(2), np.zeros(3), np.eye(3), np.zeros(3), pts)
    with pytest.raises(ValueError, match="NaN"):
        adi(np.eye(3), np.array([np.nan, 0, 0]), np.eye(3), np.zeros(3), pts)
    with pytest.raises(ValueError, match="pts"):
        add(np.eye(3), np.zeros(3), np.eye(3), np.zeros(3), np.zeros((0, 3)))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_inputs_of_either_float_dtype_give_the_float64_result(dtype):
    pts = _cloud(100)
    R_est, R_gt = Rotation.random(2, random_state=11).as_matrix()
    t_est, t_gt = np.array([1.0, 2.0, 600.0]), np.array([0.0, 0.0, 610.0])
    args = [a.astype(dtype) for a in (R_est, t_est, R_gt, t_gt, pts)]
    ref = [a.astype(np.float64) for a in args]  # same rounded inputs, computed in float64 by hand
    moved_est, moved_gt = ref[4] @ ref[0].T + ref[1], ref[4] @ ref[2].T + ref[3]
    assert add(*args) == pytest.approx(np.linalg.norm(moved_est - moved_gt, axis=1).mean(), rel=1e-12)
    assert adi(*args) == pytest.approx(cdist(moved_gt, moved_est).min(axis=1).mean(), rel=1e-12)
    assert isinstance(add(*args), float)
