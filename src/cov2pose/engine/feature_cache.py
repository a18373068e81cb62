"""Features of a frozen backbone prefix, computed once per image and shared by every run that can use them.

The cache holds one row per image of a list (for BOP: every image of the training splits, so the models of
all objects share it; the ablation and benchmark runners share it across variants and seeds too). Its file
name is a digest of what makes the features, so a stale cache cannot be read:

- the images: resolved path, size and modification time of every file (editing an image changes the key);
- the frozen network: a digest of its weights and buffers, the input size and the input normalisation.

Rows are float16 (the features of a frozen prefix keep about 3 significant digits; this halves memory).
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


def file_fingerprints(paths: Iterable[str | os.PathLike]) -> list[tuple[str, int, int]]:
    """(resolved path, size in bytes, mtime in ns) of each file."""
    prints = []
    for path in paths:
        resolved = Path(path).resolve()
        stat = resolved.stat()
        prints.append((str(resolved), stat.st_size, stat.st_mtime_ns))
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
    """The network input of each image of a list: ``{"image": (3, H, W)}`` through ``transform``."""

    def __init__(self, paths: Sequence[str | os.PathLike], transform: Callable[[dict], dict]):
        self.paths, self.transform = list(paths), transform

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index: int) -> dict:
        from cov2pose.data.base import read_rgb

        path = self.paths[index]
        return self.transform({"image": read_rgb(path), "image_path": str(path)})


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
        from safetensors.torch import load_file, save_file

        paths = sorted({str(Path(p).resolve()) for p in paths})
        file = self.path(paths)
        if not file.is_file():
            features = compute(paths).to(CACHE_DTYPE).contiguous()
            if len(features) != len(paths):
                raise RuntimeError(f"feature cache: {len(features)} rows computed for {len(paths)} images")
            file.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(file) as tmp:
                save_file({"features": features}, str(tmp), metadata={"images": json.dumps(paths)})
        features = load_file(str(file))["features"]
        return features, {path: row for row, path in enumerate(paths)}
