from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from cov2pose.pose import TranslationNormalizer


def training_translations(seed=0, m=500):
    rng = np.random.default_rng(seed)
    t = np.stack([rng.normal(0, 80, m), rng.normal(-20, 60, m), rng.uniform(600, 1400, m)], axis=1)
    t[:3] = [[5000, 0, 1000], [-4000, 10, 800], [0, 0, 90000]]  # outliers the percentiles must ignore
    return t


def test_fit_uses_per_axis_percentiles():
    t = training_translations()
    norm = TranslationNormalizer().fit(t)
    # independent per-axis loop over sorted values with linear interpolation
    for axis in range(3):
        col = np.sort(t[:, axis])

        def pct(p, col=col):
            pos = p / 100 * (len(col) - 1)
            lo = int(np.floor(pos))
            return col[lo] + (pos - lo) * (col[min(lo + 1, len(col) - 1)] - col[lo])

        assert norm.t_min[axis] == pytest.approx(pct(1.0), rel=1e-12)
        assert norm.t_range[axis] == pytest.approx(pct(99.0) - pct(1.0), rel=1e-12)
    assert norm.t_range[2] < 1000  # outlier at 90000 ignored


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_normalize_denormalize_round_trip_torch(dtype):
    t = training_translations(1)
    norm = TranslationNormalizer().fit(torch.as_tensor(t))
    x = torch.as_tensor(t[:50], dtype=dtype).reshape(5, 10, 3)
    y = norm.normalize(x)
    assert y.dtype == dtype and y.shape == x.shape
    expected = (t[:50].reshape(5, 10, 3) - norm.t_min) / norm.t_range
    np.testing.assert_allclose(y.double().numpy(), expected, rtol=1e-5 if dtype == torch.float32 else 1e-12)
    back = norm.denormalize(y)
    torch.testing.assert_close(back, x, rtol=1e-5 if dtype == torch.float32 else 1e-12, atol=1e-3)
    # most training targets land in [0, 1]
    inside = ((norm.normalize(t) >= 0) & (norm.normalize(t) <= 1)).all(1).mean()
    assert inside > 0.9


def test_numpy_round_trip():
    t = training_translations(2)
    norm = TranslationNormalizer().fit(t)
    np.testing.assert_allclose(norm.denormalize(norm.normalize(t)), t, rtol=1e-12, atol=1e-9)
    assert isinstance(norm.normalize(t), np.ndarray)


def test_json_round_trip(tmp_path):
    norm = TranslationNormalizer().fit(training_translations(3), low_percentile=5, high_percentile=95)
    d = json.loads(json.dumps(norm.to_dict()))
    again = TranslationNormalizer.from_dict(d)
    np.testing.assert_array_equal(again.t_min, norm.t_min)
    np.testing.assert_array_equal(again.t_range, norm.t_range)
    assert (again.low_percentile, again.high_percentile) == (5.0, 95.0)
    path = norm.save(tmp_path / "normalizer.json")
    loaded = TranslationNormalizer.load(path)
    x = torch.randn(4, 3, dtype=torch.float64)
    torch.testing.assert_close(loaded.normalize(x), norm.normalize(x), rtol=0, atol=0)
    assert [p.name for p in tmp_path.iterdir()] == ["normalizer.json"]  # no temp file left behind


def test_errors_before_fit_and_on_bad_input(tmp_path):
    norm = TranslationNormalizer()
    with pytest.raises(RuntimeError, match="not fitted"):
        norm.normalize(torch.zeros(3))
    with pytest.raises(RuntimeError, match="not fitted"):
        norm.to_dict()
    with pytest.raises(ValueError, match=r"\(M, 3\)"):
        norm.fit(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="NaN"):
        norm.fit(np.full((10, 3), np.nan))
    with pytest.raises(ValueError, match="percentiles"):
        norm.fit(np.zeros((10, 3)), low_percentile=99, high_percentile=1)
    fitted = TranslationNormalizer().fit(training_translations())
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        fitted.normalize(torch.zeros(4, 2))
    with pytest.raises(FileNotFoundError, match="missing.json"):
        TranslationNormalizer.load(tmp_path / "missing.json")
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ValueError, match="broken.json"):
        TranslationNormalizer.load(tmp_path / "broken.json")
    with pytest.raises(ValueError, match="t_range"):
        TranslationNormalizer.from_dict({"t_min": [0, 0, 0]})


def test_zero_range_axis_raises_or_falls_back_to_unit():
    t = training_translations()
    t[:, 2] = 700.0  # every object at the same depth
    with pytest.raises(ValueError, match="axis z"):
        TranslationNormalizer().fit(t)
    norm = TranslationNormalizer().fit(t, on_zero_range="unit")
    assert norm.t_range[2] == 1.0 and norm.t_min[2] == 700.0
    np.testing.assert_allclose(norm.denormalize(norm.normalize(t)), t, rtol=1e-12, atol=1e-9)
