from __future__ import annotations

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
