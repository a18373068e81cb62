"""Image transforms for the sample dict: the whole image resized to the backbone input (the paper crops
nothing), ImageNet normalisation, and photometric augmentation that never moves a pixel.

Geometry stays as read: R, t and K (the ORIGINAL image's intrinsics) are untouched; use
:func:`scale_intrinsics` if a consumer needs K of the resized image.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def image_to_tensor(image: np.ndarray) -> torch.Tensor:
    """uint8 (H, W, 3) -> float32 (3, H, W) in [0, 1]."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image: expected a uint8 (H, W, 3) array, got {image.dtype} {image.shape}")
    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float().div_(255.0)


def resize_image(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize (..., 3, H, W) to (..., 3, size[0], size[1]) bilinearly, antialiased when shrinking."""
    if tuple(image.shape[-2:]) == tuple(size):
        return image
    batch = image.reshape(-1, *image.shape[-3:])
    out = F.interpolate(batch, size=tuple(size), mode="bilinear", align_corners=False, antialias=True)
    return out.reshape(*image.shape[:-2], *size)


def normalize_image(
    image: torch.Tensor, mean: Sequence[float] = IMAGENET_MEAN, std: Sequence[float] = IMAGENET_STD
) -> torch.Tensor:
    """(x - mean) / std per channel of a (..., 3, H, W) tensor in [0, 1]."""
    m = torch.as_tensor(mean, dtype=image.dtype).view(3, 1, 1)
    s = torch.as_tensor(std, dtype=image.dtype).view(3, 1, 1)
    return (image - m) / s


def scale_intrinsics(K: np.ndarray, orig_size: tuple[int, int], new_size: tuple[int, int]) -> np.ndarray:
    """Intrinsics of an image resized from ``orig_size`` (H, W) to ``new_size`` (H, W).

    Pixel centres at integer coordinates (OpenCV/BOP), so ``c' = (c + 0.5) * s - 0.5``.
    """
    sy, sx = new_size[0] / orig_size[0], new_size[1] / orig_size[1]
    out = np.array(K, dtype=np.float64, copy=True)
    out[0, 0] *= sx
    out[0, 1] *= sx
    out[1, 1] *= sy
    out[0, 2] = (out[0, 2] + 0.5) * sx - 0.5
    out[1, 2] = (out[1, 2] + 0.5) * sy - 0.5
    return out.astype(np.asarray(K).dtype)


def _gray(image: torch.Tensor) -> torch.Tensor:
    w = torch.tensor([0.299, 0.587, 0.114], dtype=image.dtype).view(3, 1, 1)
    return (image * w).sum(dim=0, keepdim=True)


def _gaussian_blur(image: torch.Tensor, sigma: float) -> torch.Tensor:
    radius = max(1, math.ceil(3.0 * sigma))
    x = torch.arange(-radius, radius + 1, dtype=image.dtype)
    kernel = torch.exp(-0.5 * (x / sigma) ** 2)
    kernel = kernel / kernel.sum()
    img = image.unsqueeze(0)
    # separable blur, replicate padding so borders do not darken
    img = F.conv2d(
        F.pad(img, (radius, radius, 0, 0), mode="replicate"),
        kernel.view(1, 1, 1, -1).expand(3, 1, 1, -1),
        groups=3,
    )
    img = F.conv2d(
        F.pad(img, (0, 0, radius, radius), mode="replicate"),
        kernel.view(1, 1, -1, 1).expand(3, 1, -1, 1),
        groups=3,
    )
    return img.squeeze(0)


_RGB_TO_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
_YIQ_TO_RGB = np.linalg.inv(_RGB_TO_YIQ)


def _shift_hue(image: torch.Tensor, shift: float) -> torch.Tensor:
    # rotate the chroma about the grey axis in YIQ space: a hue shift that never changes luma
    c, s = math.cos(2 * math.pi * shift), math.sin(2 * math.pi * shift)
    m = _YIQ_TO_RGB @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ _RGB_TO_YIQ
    return torch.einsum("ij,jhw->ihw", torch.as_tensor(m, dtype=image.dtype), image)


def _worker_id() -> int:
    info = torch.utils.data.get_worker_info()
    return -1 if info is None else info.id


class PhotometricAugmentation:
    """Colour jitter, Gaussian blur and Gaussian noise on a float (3, H, W) image in [0, 1]; no geometric
    change.

    Each call draws its parameters from its own numpy Generator. With ``seed`` set the stream is reproducible:
    it is seeded with ``(seed, worker id)`` on first use in each DataLoader worker, so workers differ from
    each other but every run repeats; :meth:`seed_for` seeds it per sample instead (the training loader
    does, with the epoch and the sample's index, so that a resumed run augments as an uninterrupted one).
    ``seed=None`` uses fresh OS entropy.
    """

    def __init__(
        self,
        brightness: float = 0.3,
        contrast: float = 0.3,
        saturation: float = 0.3,
        hue: float = 0.03,
        blur_prob: float = 0.3,
        blur_sigma: tuple[float, float] = (0.3, 1.5),
        noise_prob: float = 0.5,
        noise_std: tuple[float, float] = (0.0, 0.03),
        seed: int | None = None,
    ):
        for name, v in (("brightness", brightness), ("contrast", contrast), ("saturation", saturation)):
            if not 0.0 <= v < 1.0:
                raise ValueError(f"{name}={v}: expected a jitter amplitude in [0, 1)")
        if not 0.0 <= hue <= 0.5:
            raise ValueError(f"hue={hue}: expected a hue shift amplitude in [0, 0.5] (fraction of a turn)")
        for name, p in (("blur_prob", blur_prob), ("noise_prob", noise_prob)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}={p}: expected a probability in [0, 1]")
        if not 0.0 < blur_sigma[0] <= blur_sigma[1]:
            raise ValueError(f"blur_sigma={blur_sigma}: expected 0 < low <= high (pixels)")
        if not 0.0 <= noise_std[0] <= noise_std[1]:
            raise ValueError(f"noise_std={noise_std}: expected 0 <= low <= high")
        self.brightness, self.contrast, self.saturation, self.hue = brightness, contrast, saturation, hue
        self.blur_prob, self.blur_sigma = blur_prob, (float(blur_sigma[0]), float(blur_sigma[1]))
        self.noise_prob, self.noise_std = noise_prob, (float(noise_std[0]), float(noise_std[1]))
        self.seed = seed
        self._rng: np.random.Generator | None = None
        self._rng_worker: int | None = None

    def _generator(self) -> np.random.Generator:
        worker = _worker_id()
        if self._rng is None or self._rng_worker != worker:
            self._rng = np.random.default_rng(None if self.seed is None else [self.seed, worker + 1])
            self._rng_worker = worker
        return self._rng

    def seed_for(self, key: Sequence[int]) -> None:
        """Draw the next image's parameters from ``(seed, *key)`` (e.g. epoch and sample index) instead of the
        worker's stream: the same key gives the same augmentation in any worker, and after a resume."""
        if self.seed is not None:
            self._rng = np.random.default_rng([self.seed, *(int(k) for k in key)])
            self._rng_worker = _worker_id()

    def __call__(self, image: torch.Tensor) -> torch.Tensor:
        rng = self._generator()
        out = image
        for op in rng.permutation(4):
            if op == 0 and self.brightness:
                out = out * rng.uniform(1 - self.brightness, 1 + self.brightness)
            elif op == 1 and self.contrast:
                mean = _gray(out).mean()
                out = (out - mean) * rng.uniform(1 - self.contrast, 1 + self.contrast) + mean
            elif op == 2 and self.saturation:
                g = _gray(out)
                out = (out - g) * rng.uniform(1 - self.saturation, 1 + self.saturation) + g
            elif op == 3 and self.hue:
                out = _shift_hue(out, rng.uniform(-self.hue, self.hue))
            out = out.clamp(0.0, 1.0)
        if rng.random() < self.blur_prob:
            out = _gaussian_blur(out, rng.uniform(*self.blur_sigma))
        if rng.random() < self.noise_prob:
            std = rng.uniform(*self.noise_std)
            noise = torch.from_numpy(rng.standard_normal(out.shape).astype(np.float32)).to(out.dtype)
            out = (out + std * noise).clamp(0.0, 1.0)
        return out


class PoseTransform:
    """Sample-dict transform: uint8 image -> float32 (3, *input_size) tensor, optionally augmented and
    normalised.

    Adds ``"input_size"`` (H, W) to the sample; R, t, K, mask and ids pass through unchanged.
    """

    def __init__(
        self,
        input_size: tuple[int, int] | int,
        augmentation: PhotometricAugmentation | None = None,
        normalize: bool = True,
        mean: Sequence[float] = IMAGENET_MEAN,
        std: Sequence[float] = IMAGENET_STD,
    ):
        size = (input_size, input_size) if isinstance(input_size, int) else tuple(input_size)
        if len(size) != 2 or min(size) < 1:
            raise ValueError(f"input_size={input_size}: expected (H, W) positive integers or one integer")
        self.input_size = (int(size[0]), int(size[1]))
        self.augmentation = augmentation
        self.normalize = normalize
        self.mean, self.std = tuple(mean), tuple(std)

    def __call__(self, sample: dict) -> dict:
        image = sample["image"]
        tensor = image_to_tensor(image) if isinstance(image, np.ndarray) else image.float()
        tensor = resize_image(tensor, self.input_size)
        if self.augmentation is not None:
            tensor = self.augmentation(tensor)
        if self.normalize:
            tensor = normalize_image(tensor, self.mean, self.std)
        out = dict(sample)
        out["image"] = tensor.contiguous()
        out["input_size"] = self.input_size
        return out


def collate_samples(batch: Sequence[dict]) -> dict:
    """Collate sample dicts: image/R/t/K (and other equal-shape arrays) stacked into tensors, ints into a
    LongTensor, floats into a tensor, everything else (masks of varying size or None, paths, sizes) into
    lists.
    """
    if not batch:
        raise ValueError("batch: expected at least one sample")
    out: dict = {}
    for key in batch[0]:
        values = [s[key] for s in batch]
        first = values[0]
        if (
            isinstance(first, (np.ndarray, torch.Tensor)) and key != "mask"
        ):  # masks differ in size: keep a list
            tensors = [torch.as_tensor(v) for v in values]
            if all(t.shape == tensors[0].shape for t in tensors):
                out[key] = torch.stack(tensors)
                continue
        if isinstance(first, bool) or first is None:
            out[key] = values
        elif isinstance(first, int) and all(isinstance(v, int) for v in values):
            out[key] = torch.tensor(values, dtype=torch.long)
        elif isinstance(first, float) and all(isinstance(v, (int, float)) for v in values):
            out[key] = torch.tensor(values, dtype=torch.float32)
        else:
            out[key] = values
    return out
