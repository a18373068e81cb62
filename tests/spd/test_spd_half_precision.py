"""float16 / bfloat16 into the SPD part fail with one clear message, not torch's kernel errors (issue 11)."""

from __future__ import annotations

import pytest
import torch

from cov2pose import spd
from cov2pose.pose import decode_pose

HALF = [torch.float16, torch.bfloat16]
MESSAGE = r"runs in float32 or float64.*model\.head_dtype"


def _spd(n, dtype):
    a = torch.randn(2, n, n, generator=torch.Generator().manual_seed(0))
    return (a @ a.mT + n * torch.eye(n)).to(dtype)


@pytest.mark.parametrize("dtype", HALF)
@pytest.mark.parametrize(
    "name, call",
    [
        ("spatial_covariance", lambda d: spd.spatial_covariance(torch.rand(2, 8, 3, 3).to(d))),
        ("channel_covariance", lambda d: spd.channel_covariance(torch.rand(2, 8, 3, 3).to(d))),
        ("token_covariance", lambda d: spd.token_covariance(torch.rand(2, 5, 6).to(d))),
        ("BiMap input", lambda d: spd.SPDNet([8, 4])(_spd(8, d))),
        ("BiMap weight", lambda d: spd.SPDNet([8, 4]).to(d)(_spd(8, torch.float32))),
        ("BiMap dtype", lambda d: spd.SPDNet([8, 4], dtype=d)),
        ("reeig input", lambda d: spd.reeig(_spd(4, d))),
        ("logeig input", lambda d: spd.logeig(_spd(4, d))),
        ("sqrtm input", lambda d: spd.sqrtm(_spd(4, d))),
        ("symmetric_eigh input", lambda d: spd.symmetric_eigh(_spd(4, d))),
        ("S", lambda d: decode_pose(_spd(4, d))),
    ],
)
def test_half_precision_is_refused_naming_the_supported_dtypes(dtype, name, call):
    with pytest.raises(ValueError, match=rf"^{name}: got dtype {dtype}; .*{MESSAGE}"):
        call(dtype)


def test_float32_weights_and_float64_input_are_named():
    with pytest.raises(ValueError, match=r"BiMap input: dtype torch.float64 differs from the weight's"):
        spd.SPDNet([8, 4])(_spd(8, torch.float64))
