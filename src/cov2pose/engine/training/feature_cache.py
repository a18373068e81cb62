"""Features of a frozen backbone prefix, computed once per image and shared by every run that can use them.

The cache holds one row per image of a list (for BOP: every image of the training splits, so the models of
all objects share it; the ablation and benchmark runners share it across variants and seeds too). Its file
name is a digest of what makes the features, so a stale cache cannot be read:

- the images: resolved path and a digest of the bytes of every file (editing an image changes the key, even
  when its size and modification time are kept, as ``cp -p`` and ``tar -x`` do);
- the frozen network: a digest of its weights and buffers, the input size and the input normalisation.

Rows are float16 (the features of a frozen prefix keep about 3 significant digits; this halves memory).
A cache file that cannot be read (truncated, corrupt) or does not fit its images is computed again.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import torch
from torch import Tensor, nn
from torch.utils.data import Dataset

from cov2pose._files import atomic_path

CACHE_DTYPE = torch.float16


def file_fingerprints(paths: Iterable[str | os.PathLike]) -> list[tuple[str, str]]:
    """(resolved path, SHA-256 of the content) of each file: the content, not its size and mtime, which
    ``cp -p`` and ``tar -x`` keep for an edited file."""
    prints = []
    for path in paths:
        resolved = Path(path).resolve()
        digest = hashlib.sha256()
        with open(resolved, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):  # hashlib.file_digest is Python >= 3.11
                digest.update(block)
        prints.append((str(resolved), digest.hexdigest()))
    return prints


def weights_digest(modules: Iterable[nn.Module]) -> str:
    """SHA-256 over the names, shapes and bytes of every parameter and buffer of ``modules``."""
    digest = hashlib.sha256()
    for index, module in enumerate(modules):
        for name, tensor in module.state_dict().items():
            data = tensor.detach().cpu().contiguous()
            digest.update(f"{index}.{name}:{tuple(data.shape)}:{data.dtype}".encode())
            digest.update(data.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


class ImageListDataset(Dataset):
    """The network input of each image of a list: ``{"image": (3, H, W)}`` through ``transform``.

    ``image_size``: the (H, W) every image must have (the dataset's one camera), checked as the dataset
    checks it (:func:`~cov2pose.data.base.check_image_size`); None: not checked.
    """

    def __init__(
        self,
        paths: Sequence[str | os.PathLike],
        transform: Callable[[dict], dict],
        image_size: tuple[int, int] | None = None,
    ):
        self.paths, self.transform, self.image_size = list(paths), transform, image_size

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index: int) -> dict:
        from cov2pose.data.base import check_image_size, read_rgb

        path = self.paths[index]
        image = read_rgb(path)
        if self.image_size is not None:
            check_image_size(path, image.shape[:2], self.image_size)
        return self.transform({"image": image, "image_path": str(path)})


class FeatureCache:
    """``features(paths, ...)``: the cached prefix features of ``paths``, computing and storing them once.

    Args:
        cache_dir: the folder of the cache files (made when first needed).
        network_key: what identifies the frozen network besides its weights (input size, normalisation...).
        modules: the frozen modules whose weights make the features.
    """

    def __init__(self, cache_dir: str | os.PathLike, network_key: dict, modules: Iterable[nn.Module]):
        self.cache_dir = Path(cache_dir)
        self.network_key = {**network_key, "weights": weights_digest(modules)}

    def path(self, paths: Sequence[str | os.PathLike]) -> Path:
        key = json.dumps({"network": self.network_key, "images": file_fingerprints(paths)}, sort_keys=True)
        return self.cache_dir / f"features_{hashlib.sha256(key.encode()).hexdigest()[:20]}.safetensors"

    def features(
        self,
        paths: Sequence[str | os.PathLike],
        compute: Callable[[Sequence[str | os.PathLike]], Tensor],
    ) -> tuple[Tensor, dict[str, int]]:
        """(features (M, C, h, w) float16, row of each resolved path); computed by ``compute`` if missing."""
        from safetensors.torch import save_file

        paths = sorted({str(Path(p).resolve()) for p in paths})
        file = self.path(paths)
        features = _load_rows(file, len(paths)) if file.is_file() else None
        if features is None:  # not there, or unreadable: (re)computed, and replaces a bad file atomically
            features = compute(paths).to(CACHE_DTYPE).contiguous()
            if len(features) != len(paths):
                raise RuntimeError(f"feature cache: {len(features)} rows computed for {len(paths)} images")
            with atomic_path(file) as tmp:
                save_file({"features": features}, str(tmp), metadata={"images": json.dumps(paths)})
        return features, {path: row for row, path in enumerate(paths)}


def _load_rows(file: Path, count: int) -> Tensor | None:
    """The features stored in ``file`` if it reads back with ``count`` rows, else None (a truncated or
    corrupt file, a cut copy): a cache entry is only ever a copy of what can be computed again."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        features = load_file(str(file)).get("features")
    except (SafetensorError, OSError, ValueError, RuntimeError):
        return None
    if features is None or features.dtype != CACHE_DTYPE or len(features) != count:
        return None
    return features
