"""cov2pose.metrics.bop_ar against the BOP toolkit's own code, where a checkout of it is at hand.

The toolkit (github.com/thodan/bop_toolkit) is not on PyPI: set ``COV2POSE_BOP_TOOLKIT`` to a checkout (the
folder holding ``bop_toolkit_lib``) to run these; they are skipped otherwise. Nothing of it is copied here.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cov2pose.metrics import bop_ar

TOOLKIT = os.environ.get("COV2POSE_BOP_TOOLKIT")
pytestmark = pytest.mark.skipif(
    not TOOLKIT or not os.path.isdir(os.path.join(TOOLKIT, "bop_toolkit_lib")),
    reason="COV2POSE_BOP_TOOLKIT does not point to a bop_toolkit checkout",
)
INFO = {
    "diameter": 120.0,
    "symmetries_continuous": [{"axis": [0.2, 0.1, 1.0], "offset": [1.0, -2.0, 3.0]}],
    "symmetries_discrete": [np.diag([-1.0, 1.0, -1.0, 1.0]).reshape(-1).tolist()],
}


@pytest.fixture(scope="module")
def toolkit():
    sys.path.insert(0, TOOLKIT)
    try:
        from bop_toolkit_lib import misc, pose_error, pose_matching, score
    finally:
        sys.path.remove(TOOLKIT)
    return misc, pose_error, pose_matching, score


def test_symmetries_mssd_and_mspd_match_the_toolkit(toolkit):
    misc, pose_error, _, _ = toolkit
    syms = misc.get_symmetry_transformations(INFO, 0.01)
    sym_R, sym_t = bop_ar.symmetry_transformations(INFO)
    np.testing.assert_allclose(sym_R, [s["R"] for s in syms], atol=1e-12)
    np.testing.assert_allclose(sym_t, [s["t"].ravel() for s in syms], atol=1e-12)
    rng = np.random.default_rng(0)
    points = rng.normal(size=(300, 3)) * [40, 30, 25]
    n = 20
    R_gt = Rotation.random(n, random_state=3).as_matrix()
    t_gt = rng.normal(size=(n, 3)) * 40 + [0, 0, 700]
    R = R_gt @ Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.3).as_matrix()
    t = t_gt + rng.normal(size=(n, 3)) * 15
    K = np.array([[572.4, 0, 325.3], [0, 573.6, 242.0], [0, 0, 1]])
    poses = [(R[i], t[i][:, None], R_gt[i], t_gt[i][:, None]) for i in range(n)]
    mssd = [pose_error.mssd(*p, points, syms) for p in poses]
    mspd = [pose_error.mspd(*p, K, points, syms) for p in poses]
    np.testing.assert_allclose(bop_ar.mssd_batch(R, t, R_gt, t_gt, points, sym_R, sym_t), mssd, rtol=1e-12)
    np.testing.assert_allclose(bop_ar.mspd_batch(R, t, R_gt, t_gt, K, points, sym_R, sym_t), mspd, rtol=1e-12)


class _Prepared:
    """The toolkit's renderer interface, handing out prepared depth maps (estimate first, then truth)."""

    def __init__(self, *maps):
        self.maps = list(maps)

    def render_object(self, *args):
        return {"depth": self.maps.pop(0)}


def test_vsd_matches_the_toolkit_on_the_same_depth_maps(toolkit):
    _, pose_error, _, _ = toolkit
    rng = np.random.default_rng(1)
    K = np.array([[80.0, 0, 40], [0, 80, 30], [0, 0, 1]])
    taus = list(bop_ar.VSD_TAUS)
    for _ in range(10):
        gt = np.where(rng.random((60, 80)) < 0.5, rng.uniform(500, 700, (60, 80)), 0).astype(np.float32)
        est = np.where(rng.random(gt.shape) < 0.5, gt + rng.normal(0, 40, gt.shape), 0).astype(np.float32)
        moved = gt - rng.uniform(-30, 60, gt.shape) * (rng.random(gt.shape) < 0.3)
        test = np.where(rng.random(gt.shape) < 0.9, moved, 0).astype(np.float32)
        expected = pose_error.vsd(
            None, None, None, None, test, K, 15, taus, True, 200.0, _Prepared(est, gt), 1
        )
        np.testing.assert_array_equal(bop_ar.vsd_errors(est, gt, test, K, 200.0), expected)


def test_matching_and_recall_match_the_toolkit(toolkit):
    _, _, pose_matching, score = toolkit
    rng = np.random.default_rng(2)
    thresholds = bop_ar.MSSD_THRESHOLDS
    scene_gt, scene_info, valid, errs = {}, {}, {}, []
    true_positives, targets = np.zeros(len(thresholds)), 0
    for im_id in range(60):  # 1-3 instances, 0-3 estimates, rounded errors and scores: many ties
        n_gt, n_est = int(rng.integers(1, 4)), int(rng.integers(0, 4))
        count = int(rng.integers(1, n_gt + 1))
        visib = np.round(rng.random(n_gt), 1)
        errors, scores = np.round(rng.random((n_est, n_gt)) * 0.6, 2), np.round(rng.random(n_est), 1)
        scene_gt[im_id] = [{"obj_id": 1}] * n_gt
        scene_info[im_id] = [{"visib_fract": float(v)} for v in visib]
        most_visible = sorted(range(n_gt), key=lambda g: visib[g], reverse=True)[:count]
        valid[im_id] = [g in most_visible for g in range(n_gt)]
        for est_id, s in sorted(enumerate(scores), key=lambda x: x[1], reverse=True)[:count]:
            per_gt = {g: [errors[est_id, g]] for g in range(n_gt)}
            visibs = {g: visib[g] for g in range(n_gt)}
            errs.append({"im_id": im_id, "obj_id": 1, "est_id": est_id, "score": s, "errors": per_gt,
                         "gt_visib_fracts": visibs})  # fmt: skip
        block = np.repeat(errors[..., None], len(thresholds), axis=2)
        tp, n = bop_ar.target_true_positives(block, thresholds, scores, visib, count)
        true_positives, targets = true_positives + tp, targets + n
    expected = []
    for th in thresholds:
        matches = pose_matching.match_poses_scene(0, scene_gt, scene_info, valid, errs, [th], -1)
        expected.append(score.calc_localization_scores([0], [1], matches, -1, do_print=False)["recall"])
    np.testing.assert_array_equal(true_positives / targets, expected)
