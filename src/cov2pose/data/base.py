"""What every cov2pose Dataset shares: lazy image reading, the sample dict, skipping unreadable images.

The sample dict every dataset returns::

    image       uint8 (H0, W0, 3) numpy array, or what the transform makes of it (float32 tensor (3, H, W))
    R, t, K     float32 (3, 3), (3,), (3, 3); K is the intrinsics of the ORIGINAL image
    mask        visible mask (H0, W0) uint8 in {0, 1}, or None
    scene_id, im_id, obj_id   int
    image_path  str;  orig_size  (H0, W0)
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from torch.utils.data import Dataset


class ImageReadError(OSError):
    """An image file exists (or should) but cannot be decoded."""


def _read(path: str | os.PathLike, read: Callable, kind: str, action: str):
    """``read(PIL image)`` of the file at ``path``; a missing or undecodable file raises naming it."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return read(im)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: {kind} file not found") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise ImageReadError(f"{path}: cannot {action} ({exc}); expected a readable png or jpg") from exc


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Decode a png/jpg file into a uint8 (H, W, 3) array (grey images are replicated to 3 channels)."""
    return _read(
        path, lambda im: np.asarray(im.convert("RGB"), dtype=np.uint8).copy(), "image", "decode the image"
    )


def read_mask(path: str | os.PathLike) -> np.ndarray:
    """A BOP mask png (0/255) as a uint8 (H, W) array in {0, 1}."""
    return _read(
        path, lambda im: (np.asarray(im.convert("L")) > 0).astype(np.uint8), "mask", "decode the mask"
    )


def read_image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(H, W) of an image from its header (no decoding); ImageReadError naming the file if unreadable."""
    return _read(path, lambda im: (int(im.height), int(im.width)), "image", "read the image header")


class ImageSizeError(ValueError):
    """An image of a dataset has another size than the dataset's images (its first one)."""


def image_header_ok(path: str | os.PathLike) -> bool:
    """Cheap validity check (header only, no decoding) used when a dataset is built with skip_bad."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            im.verify()
        return True
    except Exception:
        return False


class PoseSampleDataset(Dataset):
    """Base class: subclasses fill ``self._records`` and implement ``_load(record) -> sample dict``.

    With ``skip_bad=True`` images that fail a header check are dropped at construction and images that fail to
    decode later are replaced by the next readable record; both are counted in ``num_skipped`` and listed in
    ``skipped_paths`` (counted in the process that met them: DataLoader workers keep their own counts).
    Without it an unreadable image raises :class:`ImageReadError` naming the file.

    Every image must have the size of the dataset's first image (:attr:`image_size`, read from its header):
    one dataset is one camera, whose K and image size a trained network depends on. A sample of another size
    raises :class:`ImageSizeError` naming the file, with or without ``skip_bad``.
    """

    def __init__(self, transform: Callable[[dict], dict] | None = None, skip_bad: bool = False):
        self.transform = transform
        self.skip_bad = bool(skip_bad)
        self.skipped_paths: list[str] = []
        self._records: list = []
        self._image_size: tuple[int, int] | None = None

    @property
    def num_skipped(self) -> int:
        return len(self.skipped_paths)

    def __len__(self) -> int:
        return len(self._records)

    @property
    def image_size(self) -> tuple[int, int]:
        """(H, W) of every image of this dataset: the first one's, read from its header on first use."""
        if self._image_size is None:
            if not self._records:
                raise ValueError("image_size: the dataset has no samples")
            self._image_size = read_image_size(self._record_path(self._records[0]))
        return self._image_size

    def _check_image_size(self, image: np.ndarray, path: str | os.PathLike) -> None:
        """ImageSizeError naming ``path`` unless ``image`` (H, W, ...) has the dataset's image_size."""
        size = tuple(image.shape[:2])
        if size != self.image_size:
            (h, w), (h0, w0) = size, self.image_size
            raise ImageSizeError(
                f"{path}: image is {w}x{h} (WxH) but this dataset's images are {w0}x{h0} "
                f"(its first, {self._record_path(self._records[0])}); expected one image size per dataset"
            )

    def _record_path(self, record) -> str:
        return str(record.image_path)

    def image_paths(self) -> list[str]:
        """The image file of every sample, in sample order (no image is read)."""
        return [self._record_path(record) for record in self._records]

    def _load(self, record) -> dict:
        raise NotImplementedError

    def _keep_listed(self, records, listed_in: str, root: Path, split: str) -> None:
        """Keep the records whose image exists: a missing one raises FileNotFoundError naming the file and
        ``listed_in`` (with ``skip_bad`` it is counted instead, and unreadable images are dropped too); a
        split left without images raises ValueError."""
        for record in records:
            path = self._record_path(record)
            if Path(path).is_file():
                self._records.append(record)
            elif self.skip_bad:
                self.skipped_paths.append(path)
            else:
                raise FileNotFoundError(f"{path}: image not found; listed in {listed_in}")
        if self.skip_bad:
            self._drop_unreadable()
        if not self._records:
            raise ValueError(f"{root}: no readable image in split {split!r} (skipped {self.num_skipped})")

    def _drop_unreadable(self) -> None:
        """Header-check every distinct image once and drop the records of those that fail."""
        verdict: dict[str, bool] = {}
        kept = []
        for record in self._records:
            path = self._record_path(record)
            if path not in verdict:
                verdict[path] = image_header_ok(path)
                if not verdict[path]:
                    self.skipped_paths.append(path)
            if verdict[path]:
                kept.append(record)
        self._records = kept

    def __getitem__(self, index: int) -> dict:
        n = len(self._records)
        if not -n <= index < n:
            raise IndexError(f"index {index} out of range for a dataset of {n} samples")
        index %= n
        for attempt in range(n):
            record = self._records[(index + attempt) % n]
            try:
                sample = self._load(record)
            except (ImageReadError, FileNotFoundError):
                if not self.skip_bad:
                    raise
                path = self._record_path(record)
                if path not in self.skipped_paths:
                    self.skipped_paths.append(path)
                continue
            self._check_image_size(sample["image"], self._record_path(record))
            return self.transform(sample) if self.transform is not None else sample
        raise ImageReadError(f"none of the {n} images of this dataset could be read (skip_bad=True)")


def number_in_name(path: str | Path) -> int:
    """The digits of a file name's stem as a number (``frame00042.png`` -> 42), 0 when it has none."""
    digits = "".join(ch for ch in Path(path).stem if ch.isdigit())
    return int(digits) if digits else 0


def pose_sample(
    image: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray | None,
    scene_id: int,
    im_id: int,
    obj_id: int,
    image_path: str | Path,
    **extra,
) -> dict:
    """Assemble the sample dict (see the module docstring) with its dtypes."""
    sample = {
        "image": image,
        "R": np.asarray(R, dtype=np.float32).reshape(3, 3),
        "t": np.asarray(t, dtype=np.float32).reshape(3),
        "K": np.asarray(K, dtype=np.float32).reshape(3, 3),
        "mask": mask,
        "scene_id": int(scene_id),
        "im_id": int(im_id),
        "obj_id": int(obj_id),
        "image_path": str(image_path),
        "orig_size": (int(image.shape[0]), int(image.shape[1])),
    }
    sample.update(extra)
    return sample
