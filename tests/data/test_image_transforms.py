from __future__ import annotations

import numpy as np
import pytest
import torch

from cov2pose.data.transforms import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    PhotometricAugmentation,
    PoseTransform,
    image_to_tensor,
    resize_image,
    scale_intrinsics,
)


def _sample(image):
    return {
        "image": image,
        "R": np.eye(3, dtype=np.float32),
        "t": np.array([1, 2, 3], np.float32),
        "K": np.array([[30, 0, 16], [0, 31, 12], [0, 0, 1]], np.float32),
        "mask": None,
        "scene_id": 1,
        "im_id": 2,
        "obj_id": 3,
        "image_path": "x.png",
        "orig_size": image.shape[:2],
    }


def test_constant_image_normalises_to_the_closed_form():
    image = np.full((24, 32, 3), (10, 128, 250), dtype=np.uint8)
    out = PoseTransform((40, 50))(_sample(image))
    assert out["image"].shape == (3, 40, 50) and out["image"].dtype == torch.float32
    expected = (np.array([10, 128, 250]) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    np.testing.assert_allclose(out["image"].mean(dim=(1, 2)).numpy(), expected, atol=1e-5)
    assert float(out["image"].std(dim=(1, 2)).max()) < 1e-5
    assert out["input_size"] == (40, 50) and out["orig_size"] == (24, 32)
    for key in ("R", "t", "K"):
        np.testing.assert_array_equal(out[key], _sample(image)[key])


def test_resize_keeps_the_whole_image_no_crop():
    # a left/right split image stays split at the middle after resizing to another aspect ratio
    image = np.zeros((20, 40, 3), np.uint8)
    image[:, 20:] = 255
    out = resize_image(image_to_tensor(image), (30, 30))
    col = out[0].mean(dim=0)
    assert float(col[:14].max()) < 0.05 and float(col[16:].min()) > 0.95


def test_scale_intrinsics_maps_projections_like_the_resize():
    K = np.array([[500.0, 0, 320], [0, 510, 240], [0, 0, 1]])
    Ks = scale_intrinsics(K, (480, 640), (240, 160))
    X = np.array([0.1, -0.2, 2.0])
    u, v, _ = K @ X / X[2]
    us, vs, _ = Ks @ X / X[2]
    # pixel-centre convention: x' = (x + 0.5) * s - 0.5
    assert us == pytest.approx((u + 0.5) * 160 / 640 - 0.5) and vs == pytest.approx(
        (v + 0.5) * 240 / 480 - 0.5
    )


def test_augmentation_is_seeded_and_reproducible():
    image = image_to_tensor(np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8))
    a = PhotometricAugmentation(seed=5)
    b = PhotometricAugmentation(seed=5)
    first = [a(image) for _ in range(3)]
    second = [b(image) for _ in range(3)]
    for x, y in zip(first, second, strict=True):
        torch.testing.assert_close(x, y)
    assert not torch.equal(first[0], first[1])  # the stream advances
    assert not torch.equal(PhotometricAugmentation(seed=6)(image), first[0])
    assert all(float(x.min()) >= 0 and float(x.max()) <= 1 for x in first)


def test_colour_jitter_is_a_pointwise_colour_map_so_geometry_is_intact():
    # two-colour image: after jitter (no blur, no noise) every pixel of a region must share one colour
    image = np.zeros((24, 32, 3), np.uint8)
    image[...] = (40, 60, 90)
    image[5:15, 8:20] = (200, 150, 100)
    inside = np.zeros((24, 32), bool)
    inside[5:15, 8:20] = True
    aug = PhotometricAugmentation(hue=0.05, blur_prob=0.0, noise_prob=0.0, seed=1)
    for _ in range(5):
        out = aug(image_to_tensor(image)).numpy()
        for region in (inside, ~inside):
            pixels = out[:, region]
            assert np.ptp(pixels, axis=1).max() < 1e-5
        assert np.abs(out[:, inside].mean(1) - out[:, ~inside].mean(1)).max() > 0.05


def test_blur_and_noise_keep_the_object_where_it_was():
    image = np.zeros((32, 32, 3), np.uint8)
    image[10:20, 4:12] = 255
    aug = PhotometricAugmentation(blur_prob=1.0, noise_prob=1.0, noise_std=(0.01, 0.01), seed=2)
    out = aug(image_to_tensor(image)).mean(0).numpy()
    ys, xs = np.mgrid[:32, :32]
    w = np.clip(out - np.median(out), 0, None)
    cy, cx = (w * ys).sum() / w.sum(), (w * xs).sum() / w.sum()
    assert cy == pytest.approx(14.5, abs=0.5) and cx == pytest.approx(7.5, abs=0.5)


def test_train_transform_differs_from_eval_but_has_the_same_shape():
    image = np.random.default_rng(1).integers(0, 256, (24, 32, 3), dtype=np.uint8)
    train = PoseTransform(16, PhotometricAugmentation(seed=0))(_sample(image))["image"]
    evaluation = PoseTransform(16)(_sample(image))["image"]
    assert train.shape == evaluation.shape == (3, 16, 16) and not torch.equal(train, evaluation)


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="brightness"):
        PhotometricAugmentation(brightness=1.5)
    with pytest.raises(ValueError, match="input_size"):
        PoseTransform((0, 10))
    with pytest.raises(ValueError, match="uint8"):
        image_to_tensor(np.zeros((4, 4), np.uint8))
