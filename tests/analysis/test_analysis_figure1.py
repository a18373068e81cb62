from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.stats
import torch

from cov2pose.analysis.figure1 import (
    bin_by_pose_distance,
    bootstrap_spearman,
    pairwise_cosine,
    pairwise_log_euclidean,
    pairwise_se3,
    plot_alignment,
    pose_representation_alignment,
    regularized_log,
    se3_distance,
    spearman,
)
from cov2pose.pose import random_rotation, rotation_from_axis_angle


def test_se3_distance_known_value():
    R1 = torch.eye(3)
    R2 = rotation_from_axis_angle(torch.tensor([0.0, 0.0, 0.3]))
    t1, t2 = torch.zeros(3), torch.tensor([30.0, 0.0, 40.0])  # |dt| = 50
    d = se3_distance(R1, t1, R2, t2, translation_scale=100.0)
    assert float(d) == pytest.approx(math.sqrt(0.3**2 + 0.5**2), rel=1e-5)
    assert float(se3_distance(R2, t2, R2, t2)) == pytest.approx(0.0, abs=1e-3)


def test_pairwise_se3_is_symmetric_with_median_scale():
    g = torch.Generator().manual_seed(0)
    R, t = random_rotation(6, generator=g), torch.rand(6, 3, generator=g) * 100
    d, scale = pairwise_se3(R, t)
    torch.testing.assert_close(d, d.T)
    shifts = torch.cdist(t.double()[None], t.double()[None])[0]
    assert scale == pytest.approx(float(np.median(shifts[np.triu_indices(6, 1)].numpy())))


def test_log_euclidean_distance_against_scipy():
    g = torch.Generator().manual_seed(0)
    a = torch.randn(2, 5, 5, generator=g, dtype=torch.float64)
    spd = a @ a.mT + 0.5 * torch.eye(5, dtype=torch.float64)
    logs = regularized_log(spd, relative_eps=0.0)
    d = pairwise_log_euclidean(logs)
    expected = np.linalg.norm(scipy.linalg.logm(spd[0].numpy()) - scipy.linalg.logm(spd[1].numpy()), "fro")
    assert float(d[0, 1]) == pytest.approx(float(expected), rel=1e-8)
    assert float(d[0, 0]) == pytest.approx(0.0, abs=1e-6)


def test_regularized_log_handles_singular_covariances():
    features = torch.rand(1, 3, 4, 4)  # 3 channels over 16 positions: rank 2
    logs = regularized_log(torch.cov(features[0].flatten(1).T)[None])
    assert torch.isfinite(logs).all()


def test_cosine_distance_is_scale_invariant():
    f = torch.rand(3, 4, 2, 2)
    d = pairwise_cosine(torch.stack([f[0], 5 * f[0], f[1]]))
    assert float(d[0, 1]) == pytest.approx(0.0, abs=1e-12) and float(d[0, 2]) > 0


def test_spearman_matches_scipy():
    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(50, generator=g), torch.rand(50, generator=g)
    y = x + 0.3 * y
    assert spearman(x, y) == pytest.approx(scipy.stats.spearmanr(x.numpy(), y.numpy()).statistic, rel=1e-9)


def test_binning_recovers_a_growing_and_a_flat_relation():
    # 1-D "poses" on a line: a distance that grows with the pose distance and one that does not
    x = torch.linspace(0, 1, 12, dtype=torch.float64)
    pose = (x[:, None] - x[None, :]).abs()
    growing = 3 * pose
    flat = torch.full_like(pose, 0.2)
    result = bin_by_pose_distance(pose, {"growing": growing, "flat": flat}, n_bins=4)
    assert sum(result["counts"]) == 12 * 11 // 2
    means = np.array(result["growing"])
    assert np.all(np.diff(means) > 0)
    np.testing.assert_allclose(means, 3 * np.array(result["centers"]), atol=3 * 0.125)
    np.testing.assert_allclose(result["flat"], 0.2)
    assert result["growing_spearman"] == pytest.approx(1.0, abs=1e-3)
    assert math.isnan(result["flat_spearman"])  # undefined for a constant distance


def test_study_on_pose_dependent_features_and_plot(tmp_path):
    # a blob that moves across the feature map as the object turns: the spatial covariance (which positions
    # co-activate) changes with the pose, so its distance must follow the pose distance
    g = torch.Generator().manual_seed(0)
    angles = torch.linspace(0, 1.5, 10)
    R = rotation_from_axis_angle(torch.stack([torch.zeros(10), torch.zeros(10), angles], -1))
    t = torch.zeros(10, 3)
    ys, xs = torch.meshgrid(torch.arange(8.0), torch.arange(8.0), indexing="ij")
    amplitude = 0.5 + torch.rand(32, 1, 1, generator=g)
    features = []
    for a in angles:
        blob = torch.exp(-((xs - 2 - 2 * a) ** 2 + (ys - 3.5) ** 2) / (2 * 1.2**2))
        features.append(amplitude * blob + 0.05 * torch.rand(32, 8, 8, generator=g))
    result = pose_representation_alignment(torch.stack(features), R, t, n_bins=4)
    assert result["n_images"] == 10 and result["log_euclidean_spearman"] > 0.5
    png = plot_alignment(result, tmp_path / "fig" / "figure1.png")
    assert png.is_file() and png.stat().st_size > 1000


def test_paired_bootstrap_difference_is_one_minus_the_noisy_interval():
    """A distance equal to the pose distance has Spearman 1 in every resample, so its paired difference
    with a noisy one is 1 - the noisy one's draws: the interval [1 - high, 1 - low] of the noisy one."""
    g = torch.Generator().manual_seed(0)
    points = torch.rand(30, 2, generator=g, dtype=torch.float64)
    pose = torch.cdist(points, points)
    noisy = pose + 0.3 * torch.rand(30, 30, generator=g, dtype=torch.float64)
    noisy = (noisy + noisy.T) / 2
    distances = {"exact": pose, "noisy": noisy, "same": noisy.clone()}
    pairs = [("exact", "noisy"), ("noisy", "same")]
    ci = bootstrap_spearman(pose, distances, n_resamples=50, differences=pairs)
    assert ci["exact"] == pytest.approx([1.0, 1.0])
    assert ci["exact_minus_noisy"] == pytest.approx([1 - ci["noisy"][1], 1 - ci["noisy"][0]])
    assert ci["noisy_minus_same"] == pytest.approx([0.0, 0.0])
    assert 0 < ci["exact_minus_noisy"][0] < ci["exact_minus_noisy"][1] < 1


def test_bad_inputs():
    with pytest.raises(ValueError, match="same M"):
        pose_representation_alignment(torch.rand(3, 2, 2, 2), torch.eye(3).expand(4, 3, 3), torch.zeros(4, 3))
    with pytest.raises(ValueError, match="at least 3"):
        bin_by_pose_distance(torch.zeros(2, 2), {})
    with pytest.raises(ValueError, match="translation_scale"):
        se3_distance(torch.eye(3), torch.zeros(3), torch.eye(3), torch.zeros(3), translation_scale=0)
