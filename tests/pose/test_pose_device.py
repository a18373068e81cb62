"""Device consistency: pose functions keep outputs on the input device (runs where CUDA exists)."""

from __future__ import annotations

import pytest
import torch

from cov2pose.pose import (
    TranslationNormalizer,
    add_distances,
    decode_pose,
    decode_pose_euler,
    encode_pose,
    encode_pose_euler,
    pose_loss,
    random_rotation,
    rotation_from_axis_angle,
    rotation_to_quaternion,
    symmetric_geodesic_distance,
)

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


def test_pose_pipeline_on_cuda_matches_cpu():
    g = torch.Generator().manual_seed(0)
    R = random_rotation(8, generator=g, dtype=torch.float64)
    t = torch.rand(8, 3, generator=g, dtype=torch.float64)
    pts = torch.randn(20, 3, generator=g, dtype=torch.float64)
    syms = rotation_from_axis_angle(torch.tensor([[0.0, 0.0, 3.14159]], dtype=torch.float64))
    norm = TranslationNormalizer().fit(100 * torch.randn(50, 3, generator=g, dtype=torch.float64))

    def run(device):
        Rd, td = R.to(device), t.to(device)
        S = encode_pose(Rd, td).requires_grad_(True)
        out = pose_loss(*decode_pose(S), Rd, td)
        out["loss"].backward()
        R3, t3, _ = decode_pose_euler(encode_pose_euler(Rd, td))
        values = [
            S.grad,
            R3,
            t3,
            rotation_to_quaternion(Rd),
            add_distances(Rd, td, Rd, td + 0.1, pts.to(device), symmetric=True).mean(),
            symmetric_geodesic_distance(Rd, Rd @ syms.to(device), syms.to(device)).mean(),
            norm.normalize(td),
        ]
        assert all(v.device.type == torch.device(device).type for v in values)
        return [v.detach().cpu() for v in values]

    for a, b in zip(run("cpu"), run("cuda"), strict=True):
        torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-9)
