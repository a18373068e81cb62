from __future__ import annotations

import pytest
import torch

from cov2pose.models.features import extract_features


def test_features_of_chosen_samples_in_order_in_eval_mode():
    torch.manual_seed(0)
    images = torch.randn(5, 3, 8, 8)
    dataset = [{"image": image, "R": torch.eye(3)} for image in images]
    extractor = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4), torch.nn.Dropout(0.5))
    extractor.train()
    features = extract_features(extractor, dataset, batch_size=2, indices=[3, 0, 4], progress=False)
    assert extractor.training  # its mode is given back
    extractor.eval()
    with torch.no_grad():
        expected = extractor(images[[3, 0, 4]])
    torch.testing.assert_close(features, expected)
    assert features.dtype == torch.float32 and features.shape == (3, 4, 6, 6)


def test_any_callable_is_an_extractor():
    dataset = [{"image": torch.full((3, 2, 2), float(i))} for i in range(3)]
    features = extract_features(lambda x: x.mean((-2, -1)), dataset, batch_size=2, progress=False)
    torch.testing.assert_close(features, torch.arange(3.0)[:, None].expand(3, 3))


def test_features_come_in_the_asked_dtype_with_each_row_its_own_sample():
    torch.manual_seed(0)
    images = torch.randn(5, 3, 4, 4)
    dataset = [{"image": image} for image in images]
    conv = torch.nn.Conv2d(3, 2, 1)
    features = extract_features(conv, dataset, batch_size=2, progress=False, dtype=torch.float16)
    with torch.no_grad():
        expected = conv(images)
    assert features.dtype == torch.float16 and features.shape == (5, 2, 4, 4)
    torch.testing.assert_close(features.float(), expected, rtol=1e-3, atol=1e-3)  # float16's ~3 digits


def test_an_empty_dataset_is_an_error_not_an_empty_tensor():
    with pytest.raises(ValueError, match="no samples"):
        extract_features(lambda x: x, [], progress=False)
