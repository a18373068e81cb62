"""The BOP Challenge's Average Recall (BOP19 onwards): VSD, MSSD and MSPD errors, matching and recall.

Definitions follow Hodan et al., "BOP Challenge 2020 on 6D object localization" and the BOP toolkit's
``pose_error.py`` / ``eval_calc_errors.py`` / ``eval_calc_scores.py`` / ``eval_bop19_pose.py``:

- MSSD: max over model vertices of the 3D distance, min over the object's symmetry transformations
  (continuous symmetries discretised so that the vertex farthest from the axis moves at most 1% of the
  diameter per step); correct when MSSD / diameter < th, th in 0.05 .. 0.5.
- MSPD: the same with the 2D distance of the projected vertices; correct when MSPD * 640 / width < th,
  th in 5 .. 50 px.
- VSD: on distance images rendered from the estimated and the true pose against the test image's depth,
  visibility tolerance delta (15 mm), misalignment tolerances tau 0.05 .. 0.5 of the diameter; correct when
  VSD < th, th in 0.05 .. 0.5 (100 settings).
- A target (image, object, inst_count) takes the image's ``inst_count`` best-scored estimates of the object,
  matched greedily (by decreasing score) to its ``inst_count`` most visible ground-truth instances; a missing
  estimate is a miss. Recall = true positives / targets; AR of one error = mean recall over its settings;
  AR = mean of AR_VSD, AR_MSSD and AR_MSPD.

Poses are object-to-camera (``x_cam = R x_obj + t``), millimetres; K is the 3 x 3 intrinsic matrix.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

# eval_bop19_pose.py's parameters (np.arange gives the very floats the toolkit compares with)
MSSD_THRESHOLDS = np.arange(0.05, 0.51, 0.05)  # fractions of the diameter
MSPD_THRESHOLDS = np.arange(5, 51, 5).astype(np.float64)  # pixels of a 640 px wide image
VSD_TAUS = np.arange(0.05, 0.51, 0.05)  # fractions of the diameter
VSD_THRESHOLDS = np.arange(0.05, 0.51, 0.05)
VSD_DELTA_MM = 15.0
MAX_SYM_DISC_STEP = 0.01
MSPD_REFERENCE_WIDTH = 640.0
_CHUNK_VALUES = 2**22  # float64 values per intermediate array of mssd/mspd (32 MiB)


def symmetry_transformations(
    model_info: Mapping, max_sym_disc_step: float = MAX_SYM_DISC_STEP
) -> tuple[np.ndarray, np.ndarray]:
    """The symmetry transformations of a ``models_info.json`` entry: rotations (S, 3, 3), translations (S, 3).

    Identity first, then the discrete ones (row-major 4 x 4 ``symmetries_discrete``); with continuous
    symmetries every discrete one (identity included) is composed with ceil(pi / max_sym_disc_step)
    rotations by multiples of 2 pi / that count about each continuous axis through its offset, as the
    BOP toolkit's ``get_symmetry_transformations`` enumerates them.
    """
    from scipy.spatial.transform import Rotation

    discrete_R, discrete_t = [np.eye(3)], [np.zeros(3)]
    for matrix in model_info.get("symmetries_discrete", []):
        matrix = np.asarray(matrix, dtype=np.float64).reshape(4, 4)
        discrete_R.append(matrix[:3, :3])
        discrete_t.append(matrix[:3, 3])
    continuous_R: list[np.ndarray] = []
    continuous_t: list[np.ndarray] = []
    for symmetry in model_info.get("symmetries_continuous", []):
        axis = np.asarray(symmetry["axis"], dtype=np.float64)
        offset = np.asarray(symmetry["offset"], dtype=np.float64).reshape(3)
        count = int(np.ceil(np.pi / max_sym_disc_step))
        angles = np.arange(count) * (2.0 * np.pi / count)
        rotations = Rotation.from_rotvec(angles[:, None] * (axis / np.linalg.norm(axis))).as_matrix()
        continuous_R.extend(rotations)
        continuous_t.extend(offset - rotations @ offset)  # rotation about the axis through the offset
    if not continuous_R:
        return np.stack(discrete_R), np.stack(discrete_t)
    Rd, td, Rc, tc = (np.stack(a) for a in (discrete_R, discrete_t, continuous_R, continuous_t))
    R = np.einsum("cij,djk->dcik", Rc, Rd).reshape(-1, 3, 3)
    t = (np.einsum("cij,dj->dci", Rc, td) + tc[None]).reshape(-1, 3)
    return R, t


def _checked(R_est, t_est, R_gt, t_gt, points, sym_R, sym_t):
    from cov2pose.metrics.pose_errors import _points, _pose_pairs

    R_est, t_est, R_gt, t_gt = _pose_pairs(R_est, t_est, R_gt, t_gt)
    sym_R = np.asarray(sym_R, dtype=np.float64).reshape(-1, 3, 3)
    sym_t = np.asarray(sym_t, dtype=np.float64).reshape(-1, 3)
    if len(sym_R) == 0 or len(sym_R) != len(sym_t):
        raise ValueError(
            f"sym_R, sym_t: expected S >= 1 rotations (S, 3, 3) and translations (S, 3), got {len(sym_R)} "
            f"and {len(sym_t)} (symmetry_transformations gives them, identity included)"
        )
    return R_est, t_est, R_gt, t_gt, _points(points), sym_R, sym_t


def _pair_max_distances(est, pair_pose, R, t, points) -> np.ndarray:
    """(M,) max over vertices of ||est[pair_pose] - f(R p + t)|| for M (pose, symmetry) pairs; est (N, P, D),
    D = 3 (3D points) or 2 (pixels, R and t then carry K and the points are projected)."""
    m_total, p = len(pair_pose), len(points)
    out = np.empty(m_total)
    step = max(1, _CHUNK_VALUES // (p * 3))
    for start in range(0, m_total, step):
        stop = min(m_total, start + step)
        # one GEMM for every pair: (P, 3) @ (3, pairs * 3)
        moved = (points @ R[start:stop].reshape(-1, 3).T).reshape(p, stop - start, 3) + t[start:stop]
        moved = moved.transpose(1, 0, 2)
        if est.shape[-1] == 2:
            moved = moved[..., :2] / moved[..., 2:]
        diff = moved - est[pair_pose[start:stop]]
        out[start:stop] = np.einsum("mpd,mpd->mp", diff, diff).max(axis=1)
    return np.sqrt(out)


def _min_max_distances(est, R_sym, t_sym, points) -> np.ndarray:
    """(N,) min over S symmetric ground-truth poses (N, S, 3, 3), (N, S, 3) of the max vertex distance.

    Exact branch and bound: the max over a subset of the vertices bounds each symmetry's max from below,
    so only the symmetries whose bound is below the best full max found yet are evaluated on every
    vertex (with 630 transformations of a continuous symmetry, a few of them).
    """
    n, s = R_sym.shape[:2]
    every = np.repeat(np.arange(n), s)
    subset = _subset_indices(points)
    lower = _pair_max_distances(
        est[:, subset], every, R_sym.reshape(-1, 3, 3), t_sym.reshape(-1, 3), points[subset]
    ).reshape(n, s)
    best = np.argmin(lower, axis=1)
    rows = np.arange(n)
    upper = _pair_max_distances(est, rows, R_sym[rows, best], t_sym[rows, best], points)
    pose, sym = np.nonzero(lower < upper[:, None])
    full = _pair_max_distances(est, pose, R_sym[pose, sym], t_sym[pose, sym], points)
    np.minimum.at(upper, pose, full)
    return upper


def _subset_indices(points, count: int = 64) -> np.ndarray:
    """Vertices likely to hold the max distance: the farthest from the centroid and an even spread."""
    if len(points) <= 2 * count:
        return np.arange(len(points))
    far = np.argsort(-np.linalg.norm(points - points.mean(axis=0), axis=1))[:count]
    return np.unique(np.concatenate([far, np.linspace(0, len(points) - 1, count).astype(int)]))


def mssd_batch(R_est, t_est, R_gt, t_gt, points, sym_R, sym_t) -> np.ndarray:
    """MSSD of N poses (mm): rotations (N, 3, 3), translations (N, 3), model vertices (P, 3), symmetry
    transformations (S, 3, 3), (S, 3) from :func:`symmetry_transformations` -> (N,)."""
    R_est, t_est, R_gt, t_gt, points, sym_R, sym_t = _checked(R_est, t_est, R_gt, t_gt, points, sym_R, sym_t)
    est = np.einsum("pj,nij->npi", points, R_est) + t_est[:, None]
    R, t = _symmetric_poses(R_gt, t_gt, sym_R, sym_t)
    return _min_max_distances(est, R, t, points)


def _symmetric_poses(R_gt, t_gt, sym_R, sym_t) -> tuple[np.ndarray, np.ndarray]:
    """The ground-truth poses composed with every symmetry: (N, S, 3, 3) R_gt S_R and (N, S, 3)
    R_gt S_t + t_gt."""
    R = np.einsum("nij,sjk->nsik", R_gt, sym_R)
    return R, np.einsum("nij,sj->nsi", R_gt, sym_t) + t_gt[:, None]


def _intrinsics(K, n: int) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    K = np.broadcast_to(K, (n, 3, 3)) if K.shape == (3, 3) else K
    if K.shape != (n, 3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"K: expected a finite (3, 3) or ({n}, 3, 3) intrinsic matrix, got shape {K.shape}")
    return K


def mspd_batch(R_est, t_est, R_gt, t_gt, K, points, sym_R, sym_t) -> np.ndarray:
    """MSPD of N poses (px): as :func:`mssd_batch`, with K (3, 3) or (N, 3, 3) -> (N,) pixel distances."""
    R_est, t_est, R_gt, t_gt, points, sym_R, sym_t = _checked(R_est, t_est, R_gt, t_gt, points, sym_R, sym_t)
    K = _intrinsics(K, len(R_est))
    est = np.einsum("pj,nij->npi", points, K @ R_est) + (K @ t_est[..., None])[:, None, :, 0]
    est = est[..., :2] / est[..., 2:]
    R, t = _symmetric_poses(R_gt, t_gt, sym_R, sym_t)
    return _min_max_distances(est, K[:, None] @ R, (K[:, None] @ t[..., None])[..., 0], points)


def centres_within_diameter(t_est, t_gt, diameter: float) -> np.ndarray:
    """(N,) bool ||t_est - t_gt|| < diameter: the toolkit scores MSSD as infinite elsewhere."""
    diff = np.asarray(t_est, dtype=np.float64) - np.asarray(t_gt, dtype=np.float64)
    return np.linalg.norm(diff, axis=-1) < diameter


def sphere_projections_overlap(t_est, t_gt, radius: float) -> np.ndarray:
    """(N,) bool: whether the projections of two spheres of ``radius`` centred at t_est and t_gt (N, 3)
    overlap (the toolkit's approximation); VSD is 1 where they do not, without rendering."""
    t_est, t_gt = (np.asarray(t, dtype=np.float64).reshape(-1, 3) for t in (t_est, t_gt))
    z_est, z_gt = t_est[:, 2], t_gt[:, 2]
    ok = (z_est != 0) & (z_gt != 0)
    z_est, z_gt = np.where(ok, z_est, 1.0), np.where(ok, z_gt, 1.0)
    gap = np.linalg.norm(t_est[:, :2] / z_est[:, None] - t_gt[:, :2] / z_gt[:, None], axis=-1)
    return ok & (gap < radius * (1.0 / z_est + 1.0 / z_gt))


def depth_to_distance(depth, K) -> np.ndarray:
    """Distance from the camera centre of the 3D point seen at each pixel: depth (..., H, W), K (3, 3);
    0 stays 0."""
    depth = np.asarray(depth)
    K = np.asarray(K, dtype=np.float64)
    ys, xs = np.indices(depth.shape[-2:])
    x = (xs - K[0, 2]) / K[0, 0]
    y = (ys - K[1, 2]) / K[1, 1]
    return np.sqrt((x * depth) ** 2 + (y * depth) ** 2 + depth.astype(np.float64) ** 2)


def _visible(dist_test, dist_model, delta: float) -> np.ndarray:
    """BOP19 visibility: the model surface is visible where it is no more than delta behind the test
    surface, or where the test depth is missing."""
    diff = dist_model.astype(np.float32) - dist_test.astype(np.float32)
    return ((diff <= delta) | (dist_test == 0)) & (dist_model > 0)


def vsd_errors(
    depth_est,
    depth_gt,
    depth_test,
    K,
    diameter: float,
    taus: Sequence[float] = tuple(VSD_TAUS),
    delta: float = VSD_DELTA_MM,
) -> np.ndarray:
    """VSD (step cost, distances normalised by the diameter) of one estimate per tau -> (T,) in [0, 1].

    Args:
        depth_est, depth_gt: (H, W) depth (mm) of the model rendered alone in the estimated and the true
            pose, 0 where it is not drawn.
        depth_test: (H, W) depth (mm) of the test image, 0 where the sensor has none.
        K: (3, 3) intrinsics of the image; diameter: of the model (mm); delta: visibility tolerance (mm).
    """
    shapes = {np.shape(d) for d in (depth_est, depth_gt, depth_test)}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ValueError(f"depth_est, depth_gt, depth_test: expected (H, W) maps of one size, got {shapes}")
    dist_test, dist_gt, dist_est = (depth_to_distance(d, K) for d in (depth_test, depth_gt, depth_est))
    visib_gt = _visible(dist_test, dist_gt, delta)
    visib_est = _visible(dist_test, dist_est, delta) | (visib_gt & (dist_est > 0))
    inter, union = visib_gt & visib_est, (visib_gt | visib_est).sum()
    tau = np.asarray(taus, dtype=np.float64)
    if union == 0:
        return np.ones(len(tau))
    dists = np.abs(dist_gt[inter] - dist_est[inter]) / diameter
    mismatched = (dists[None, :] >= tau[:, None]).sum(axis=1)
    return (mismatched + (union - inter.sum())) / float(union)


def normalised_point_errors(R_est, t_est, R_gt, t_gt, K, points, sym_R, sym_t, diameter: float, width: int):
    """The errors the toolkit compares with the MSSD and MSPD thresholds, for N pose pairs:
    ``{"mssd": MSSD / diameter (inf where the centres are a diameter or more apart), "mspd": MSPD * 640 /
    width}``, each (N,)."""
    if not (np.isfinite(diameter) and diameter > 0) or not width > 0:
        raise ValueError(
            f"diameter={diameter}, width={width}: expected a positive diameter (mm) and width (px)"
        )
    mssd = mssd_batch(R_est, t_est, R_gt, t_gt, points, sym_R, sym_t)
    mssd = np.where(centres_within_diameter(t_est, t_gt, diameter), mssd, np.inf)
    mspd = mspd_batch(R_est, t_est, R_gt, t_gt, K, points, sym_R, sym_t)
    return {"mssd": mssd / float(diameter), "mspd": (MSPD_REFERENCE_WIDTH / float(width)) * mspd}


def target_true_positives(errors, thresholds, scores, visib_fract, inst_count: int) -> tuple[np.ndarray, int]:
    """True positives of one target (image, object) for each of C settings, and its number of targets.

    Args:
        errors: (E, G, C) error of each of the image's E estimates of the object against each of its G
            ground-truth instances (scene_gt order), per setting, already normalised like ``thresholds``.
        thresholds: (C,) correctness thresholds; an error counts when strictly below.
        scores: (E,) confidences: the ``inst_count`` best (ties: first listed) are kept.
        visib_fract: (G,) visible fractions: the ``inst_count`` most visible instances (ties: lowest gt
            id) are the targets.

    Estimates are matched greedily by decreasing score, each to the unmatched target of least error.
    Returns ((C,) true positive counts, min(inst_count, G)).
    """
    errors = np.asarray(errors, dtype=np.float64)
    thresholds = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    n_est, n_gt = len(np.asarray(scores).reshape(-1)), len(np.asarray(visib_fract).reshape(-1))
    if errors.shape != (n_est, n_gt, len(thresholds)):
        raise ValueError(
            f"errors: expected shape (E, G, C) = ({n_est}, {n_gt}, {len(thresholds)}), got {errors.shape}"
        )
    valid = np.zeros(n_gt, dtype=bool)
    valid[np.argsort(-np.asarray(visib_fract, dtype=np.float64), kind="stable")[:inst_count]] = True
    kept = errors[np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")[:inst_count]][:, valid]
    if kept.shape[:2] == (1, 1):  # the usual target: one estimate, one instance
        return (kept[0, 0] < thresholds).astype(np.int64), int(valid.sum())
    true_positives = np.zeros(len(thresholds), dtype=np.int64)
    for c, threshold in enumerate(thresholds):
        free = np.ones(kept.shape[1], dtype=bool)
        for row in kept[:, :, c]:
            candidates = np.where(free & (row < threshold), row, np.inf)
            if np.isfinite(candidates).any():
                free[int(np.argmin(candidates))] = False  # argmin: first of equal errors, as the toolkit
                true_positives[c] += 1
    return true_positives, int(valid.sum())


def recall_per_setting(true_positives, targets) -> np.ndarray:
    """(C,) recall of each setting from per-target true positives (M, C) and target counts (M,)."""
    true_positives = np.atleast_2d(np.asarray(true_positives, dtype=np.float64))
    if len(true_positives) != len(np.atleast_1d(targets)):
        raise ValueError(
            f"true_positives, targets: expected one row per target, got {len(true_positives)} rows and "
            f"{len(np.atleast_1d(targets))} targets"
        )
    total = float(np.sum(targets))
    return true_positives.sum(axis=0) / total if total > 0 else np.zeros(true_positives.shape[1])


def average_recall(true_positives, targets) -> float:
    """Mean recall over the settings of one error (AR_VSD, AR_MSSD or AR_MSPD), in [0, 1]."""
    return float(recall_per_setting(true_positives, targets).mean())


def vsd_settings(vsd_per_tau) -> np.ndarray:
    """(..., T) VSD errors per tau -> (..., T * Th) errors per (tau, threshold) setting, to compare with
    :data:`VSD_SETTING_THRESHOLDS`."""
    return np.repeat(np.asarray(vsd_per_tau, dtype=np.float64), len(VSD_THRESHOLDS), axis=-1)


VSD_SETTING_THRESHOLDS = np.tile(VSD_THRESHOLDS, len(VSD_TAUS))
