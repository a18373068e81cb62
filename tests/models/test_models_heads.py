from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import torch

from cov2pose.models import HEAD_NAMES, auto_spd_dims, build_head
from cov2pose.pose import decode_pose, encode_pose, geodesic_distance, pose_loss, random_rotation
from cov2pose.spd import spatial_covariance


def _features(shape, seed=0, dtype=torch.float32):
    # ReLU-like positive activations, as after a CNN's last block
    return torch.rand(*shape, generator=torch.Generator().manual_seed(seed), dtype=dtype) * 2


def _targets(batch, seed=1):
    g = torch.Generator().manual_seed(seed)
    return random_rotation(batch, generator=g), torch.rand(batch, 3, generator=g)


def _assert_rotations(R):
    eye = torch.eye(3, dtype=R.dtype).expand_as(R)
    torch.testing.assert_close(R.mT @ R, eye, atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(R.shape[0]), atol=1e-5, rtol=0)


@pytest.mark.parametrize(
    ("n", "expected"),
    [
        # 289 (4 / 289)^(k/4) = 99.1, 34.0, 11.7 -> powers of two 128, 32, 16
        (289, [289, 128, 32, 16, 4]),
        (64, [64, 32, 16, 8, 4]),
        (49, [49, 32, 16, 8, 4]),
        (625, [625, 128, 64, 16, 4]),
        (16, [16, 8, 4]),
        (4, [4, 4]),
    ],
)
def test_auto_spd_dims_examples(n, expected):
    assert auto_spd_dims(n) == expected


@pytest.mark.parametrize("n", [3, 4, 5, 9, 17, 100, 196, 289, 1000, 2304])
@pytest.mark.parametrize("out_dim", [3, 4])
def test_auto_spd_dims_properties(n, out_dim):
    if n < out_dim:
        with pytest.raises(ValueError, match="covariance size"):
            auto_spd_dims(n, out_dim)
        return
    dims = auto_spd_dims(n, out_dim)
    assert dims[0] == n and dims[-1] == out_dim and 2 <= len(dims) <= 5
    assert all(b < a for a, b in zip(dims[:-1], dims[1:-1], strict=False))  # strictly decreasing inside
    assert all(math.log2(d).is_integer() for d in dims[1:-1])


# head -> (feature shape of one image, expected SPD output size or None)
CASES = {
    "spd": ((8, 4, 4), 4),
    "channel_spd": ((8, 4, 4), 4),
    "mlp": ((8, 4, 4), None),
    "log_tangent": ((8, 4, 4), 4),
    "euler_spd": ((8, 4, 4), 3),
    "gap_mlp": ((8, 4, 4), None),
    "token_spd": ((10, 6), 4),  # T = 10 tokens of D = 6
}


def test_every_head_has_a_case():
    assert set(CASES) == set(HEAD_NAMES)


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_head_shapes_rotations_and_loss(name, dtype, train_loss):
    shape, spd_size = CASES[name]
    torch.manual_seed(0)
    head = build_head(name, shape, dtype=dtype)
    features = _features((3, *shape)).requires_grad_(True)
    out = head(features)
    assert set(out) == {"R", "t", "u", "v", "spd", "valid"}
    assert out["R"].shape == (3, 3, 3) and out["t"].shape == (3, 3)
    assert out["R"].dtype == torch.float32 and out["t"].dtype == torch.float32
    _assert_rotations(out["R"])
    if spd_size is None:
        assert out["spd"] is None
    else:
        assert out["spd"].shape == (3, spd_size, spd_size) and out["spd"].dtype == dtype
        assert bool((torch.linalg.eigvalsh(out["spd"]) > 0).all())
    if name == "euler_spd":
        assert out["u"] is None and out["v"] is None
    else:
        assert out["u"].shape == (3, 3) and out["v"].shape == (3, 3)
    R_gt, t_gt = _targets(3)
    parts = train_loss(name, out, R_gt, t_gt)
    assert parts["loss"].ndim == 0 and torch.isfinite(parts["loss"])
    parts["loss"].backward()
    assert features.grad is not None and features.grad.dtype == torch.float32
    assert torch.isfinite(features.grad).all() and features.grad.abs().sum() > 0
    grads = [p.grad for p in head.parameters()]
    assert grads and all(g is not None and torch.isfinite(g).all() for g in grads)
    if spd_size is not None:
        assert all(p.dtype == dtype for p in head.parameters())
        assert len(head.reeig_layers) == len(head.dims) - 1


def test_spd_head_gradient_matches_finite_differences():
    # pool -> SPDNet -> Cholesky decode -> pose loss, all in float64 (the head's float32 output cast skipped),
    # against finite differences
    torch.manual_seed(0)
    head = build_head("spd", (6, 3, 3), dtype=torch.float64)
    assert head.dims == [9, 8, 4]
    R_gt, t_gt = _targets(2)
    features = _features((2, 6, 3, 3), dtype=torch.float64).requires_grad_(True)

    def loss(f):
        R, t, u, v = decode_pose(head.reduce(head.pool(f)))
        return pose_loss(R, t, u, v, R_gt.double(), t_gt.double())["loss"]

    assert torch.autograd.gradcheck(loss, (features,), eps=1e-6, atol=1e-6, rtol=1e-4)


def test_float32_and_float64_heads_agree():
    torch.manual_seed(0)
    h64 = build_head("spd", (32, 4, 4), dtype=torch.float64)
    h32 = build_head("spd", (32, 4, 4), dtype=torch.float32)
    with torch.no_grad():
        for a, b in zip(h32.spdnet.bimap_layers, h64.spdnet.bimap_layers, strict=True):
            a.weight.copy_(b.weight.float())
    features = _features((2, 32, 4, 4))
    o32, o64 = h32(features), h64(features)
    torch.testing.assert_close(o32["R"], o64["R"], atol=1e-4, rtol=0)
    torch.testing.assert_close(o32["t"], o64["t"], atol=1e-4, rtol=0)


def test_float64_head_computes_the_covariance_in_float64():
    head = build_head("spd", (8, 2, 2), dtype=torch.float64)
    features = _features((2, 8, 2, 2))
    expected = spatial_covariance(features.double())
    torch.testing.assert_close(head.pool(features), expected, atol=0, rtol=0)


def test_head_ignores_autocast():
    torch.manual_seed(0)
    head = build_head("spd", (16, 3, 3), dtype=torch.float32)
    features = _features((2, 16, 3, 3))
    plain = head(features)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        mixed = head(features)
    assert mixed["spd"].dtype == torch.float32
    torch.testing.assert_close(mixed["spd"], plain["spd"])


def test_pool_to_averages_blocks_before_the_covariance():
    head = build_head("spd", (8, 4, 4), pool_to=(2, 2))
    assert head.dims[0] == 4
    features = _features((1, 8, 4, 4))
    # independent: 2 x 2 block means by reshaping
    blocks = features.reshape(1, 8, 2, 2, 2, 2).mean((3, 5))
    torch.testing.assert_close(head.pool(features), spatial_covariance(blocks))


def test_trace_normalisation_gives_mean_eigenvalue_one():
    head = build_head("spd", (8, 3, 3), cov_normalize="trace", dtype=torch.float64)
    cov = head.pool(_features((2, 8, 3, 3)) * 7)
    torch.testing.assert_close(torch.linalg.eigvalsh(cov).mean(-1), torch.ones(2, dtype=torch.float64))


def test_mlp_head_uses_each_unique_covariance_entry_once():
    head = build_head("mlp", (8, 3, 3))
    n = 9
    assert head.mlp[0].in_features == n * (n + 1) // 2
    values = torch.arange(n * n, dtype=torch.float32).reshape(n, n)
    picked = values.flatten()[head.triu_flat_index]
    expected = torch.cat([values[i, i:] for i in range(n)])  # row by row, upper triangle
    torch.testing.assert_close(picked, expected)


def test_log_tangent_head_trains_on_logm_distance(train_loss):
    torch.manual_seed(0)
    head = build_head("log_tangent", (8, 3, 3), dtype=torch.float64)
    out = head(_features((2, 8, 3, 3)))
    R_gt, t_gt = _targets(2)
    loss = train_loss("log_tangent", out, R_gt, t_gt)["loss"]
    Z = out["spd"].detach().numpy()
    Z_gt = encode_pose(R_gt.double(), t_gt.double()).numpy()
    expected = np.mean(
        [
            np.linalg.norm(scipy.linalg.logm(a) - scipy.linalg.logm(b), "fro") ** 2
            for a, b in zip(Z, Z_gt, strict=True)
        ]
    )
    assert loss.item() == pytest.approx(float(expected), rel=1e-6)
    # zero when the SPD output is the label itself
    zero = train_loss("log_tangent", {**out, "spd": torch.from_numpy(Z_gt)}, R_gt, t_gt)["loss"]
    assert float(zero) == pytest.approx(0.0, abs=1e-9)


def test_euler_head_loss_is_geodesic_plus_translation(train_loss):
    torch.manual_seed(0)
    head = build_head("euler_spd", (8, 3, 3))
    out = head(_features((2, 8, 3, 3)))
    R_gt, t_gt = _targets(2)
    parts = train_loss("euler_spd", out, R_gt, t_gt)
    expected = geodesic_distance(out["R"], R_gt).mean() + (out["t"] - t_gt).norm(dim=-1).mean()
    torch.testing.assert_close(parts["loss"], expected)


def test_gap_mlp_works_on_maps_and_tokens():
    head_map = build_head("gap_mlp", (8, 3, 3))
    head_tok = build_head("gap_mlp", (10, 8))
    assert head_map(_features((2, 8, 3, 3)))["R"].shape == (2, 3, 3)
    assert head_tok(_features((2, 10, 8)))["R"].shape == (2, 3, 3)
    assert head_map.reeig_layers == []


def test_reeig_lifted_fraction_is_reported():
    # rank-deficient input (2 channels over 9 positions): the first ReEig must lift eigenvalues
    head = build_head("spd", (2, 3, 3), spd_dims=[9, 8, 4])
    head(_features((1, 2, 3, 3)))
    fractions = [layer.last_lifted_fraction for layer in head.reeig_layers]
    assert len(fractions) == 2 and fractions[0] > 0.5


def test_head_without_reeig_is_the_plain_bimap_stack():
    torch.manual_seed(0)
    plain = build_head("spd", (20, 3, 3), spd_dims=[9, 8, 4], reeig=False, dtype=torch.float64)
    assert plain.reeig_layers == []
    features = _features((2, 20, 3, 3), dtype=torch.float64)  # 20 channels over 9 positions: full rank
    out = plain(features)
    w1, w2 = (b.weight.detach() for b in plain.spdnet.bimap_layers)
    cov = spatial_covariance(features)
    torch.testing.assert_close(out["spd"], w2.T @ (w1.T @ cov @ w1) @ w2, rtol=1e-9, atol=1e-12)
    eye = torch.eye(3, dtype=out["R"].dtype).expand(2, 3, 3)
    torch.testing.assert_close(out["R"].transpose(-1, -2) @ out["R"], eye, atol=1e-5, rtol=0)


def test_channel_covariance_head_warns_when_heavy():
    with pytest.warns(UserWarning, match="heavy"):
        build_head("channel_spd", (1100, 2, 2))


def test_head_errors():
    with pytest.raises(ValueError, match="unknown head 'spdd'.*spd"):
        build_head("spdd", (8, 4, 4))
    with pytest.raises(ValueError, match="first size must equal the covariance size N = 16"):
        build_head("spd", (8, 4, 4), spd_dims=[15, 8, 4])
    with pytest.raises(ValueError, match="last size to be 4"):
        build_head("spd", (8, 4, 4), spd_dims=[16, 8, 3])
    with pytest.raises(ValueError, match="last size to be 3"):
        build_head("euler_spd", (8, 4, 4), spd_dims=[16, 8, 4])
    with pytest.raises(ValueError, match="must not increase"):
        build_head("spd", (8, 4, 4), spd_dims=[16, 32, 4])
    with pytest.raises(ValueError, match="token_spd"):
        build_head("spd", (10, 6))
    with pytest.raises(ValueError, match="ViT"):
        build_head("token_spd", (8, 4, 4))
    with pytest.raises(ValueError, match="pool_to"):
        build_head("channel_spd", (8, 4, 4), pool_to=(2, 2))
    with pytest.raises(ValueError, match="smaller than the 4 x 4"):
        build_head("spd", (8, 1, 3))
    head = build_head("spd", (8, 4, 4))
    with pytest.raises(ValueError, match=r"\(B, C, h, w\)"):
        head(torch.zeros(2, 8, 16))


def test_loss_kind_pose_trains_a_head_with_its_own_loss_on_it():
    from cov2pose.models.heads import OWN_LOSSES, head_loss
    from cov2pose.pose import LOSSES

    assert head_loss("pose", "log_tangent") == "log_tangent"
    assert head_loss("pose", "euler_spd") == "pose_without_6d"
    assert head_loss("pose", "spd") == "pose" and head_loss("symmetric", "mlp") == "symmetric"
    assert set(OWN_LOSSES) <= set(HEAD_NAMES) and set(OWN_LOSSES.values()) <= set(LOSSES)
