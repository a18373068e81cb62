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
import stat
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from torch.utils.data import Dataset


class ImageReadError(OSError):
    """An image file exists (or should) but cannot be decoded."""


class ImageModeError(ImageReadError, ValueError):
    """An image that decodes but is not an opaque colour image (grey, 16-bit, transparent)."""


# Modes Pillow converts to RGB without inventing anything: palette, bilevel, other colour spaces, padding.
_COLOUR_MODES = ("RGB", "RGBA", "RGBX", "RGBa", "P", "PA", "1", "CMYK", "YCbCr", "LAB", "HSV")


def check_colour_mode(path: str | os.PathLike, mode: str, bands: int) -> None:
    """ImageModeError unless ``mode`` is a colour mode: a grey or 16-bit image is refused by name, not
    guessed at (a 16-bit grey PNG read as 8 bits is all white; the network saw colour images)."""
    if mode not in _COLOUR_MODES:
        raise ImageModeError(
            f"{path}: image has {bands} channel(s) (mode {mode}); the model expects 8-bit 3-channel RGB "
            "images: convert it to RGB first"
        )


def _regular_file(path: str | os.PathLike, kind: str) -> None:
    """A missing file or one that is not a regular file (a FIFO would block the reader) raises naming it."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: {kind} file not found") from None
    except OSError as exc:  # a symlink loop, no permission
        raise ImageReadError(f"{path}: cannot open the {kind} file ({exc.strerror})") from None
    if not stat.S_ISREG(mode):
        raise ImageReadError(f"{path}: not a regular file (a folder, FIFO or device); expected a {kind} file")


def _read(path: str | os.PathLike, read: Callable, kind: str, action: str):
    """``read(PIL image)`` of the file at ``path``; a missing, undecodable or huge file raises naming it."""
    from PIL import Image, UnidentifiedImageError

    _regular_file(path, kind)
    try:
        with warnings.catch_warnings():  # a header claiming a huge size: refused, not decoded for minutes
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                return read(im)
    except ImageReadError:
        raise
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: {kind} file not found") from None
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
        raise ImageReadError(f"{path}: cannot {action}: {exc}") from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise ImageReadError(f"{path}: cannot {action} ({exc}); expected a readable png or jpg") from exc


def _opaque_rgb(im, path) -> np.ndarray:
    """(H, W, 3) uint8 of a colour image; transparency is refused (what lies under it is not known, and
    compositing over any colour would show the network a background it never saw)."""
    check_colour_mode(path, im.mode, len(im.getbands()))
    if im.mode == "P" and "transparency" in im.info or im.mode in ("PA", "RGBa"):
        im = im.convert("RGBA")
    if im.mode != "RGBA":
        return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    rgba = np.asarray(im, dtype=np.uint8)
    if (rgba[..., 3] != 255).any():
        raise ImageModeError(
            f"{path}: image has 4 channel(s) (mode RGBA) with transparent pixels; the model expects opaque "
            "RGB images: composite it over its real background first"
        )
    return rgba[..., :3].copy()


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Decode a png/jpg colour image into a uint8 (H, W, 3) array: the one image reader of train, evaluate
    and predict. Grey, 16-bit and transparent images raise :class:`ImageModeError` naming the file."""
    return _read(path, lambda im: _opaque_rgb(im, path), "image", "decode the image")


def read_mask(path: str | os.PathLike) -> np.ndarray:
    """A BOP mask png (0/255) as a uint8 (H, W) array in {0, 1}."""
    return _read(
        path, lambda im: (np.asarray(im.convert("L")) > 0).astype(np.uint8), "mask", "decode the mask"
    )


def read_image_header(path: str | os.PathLike) -> tuple[str, int, tuple[int, int]]:
    """(mode, bands, (H, W)) of an image from its header (no decoding); ImageReadError naming the file."""
    return _read(
        path,
        lambda im: (im.mode, len(im.getbands()), (int(im.height), int(im.width))),
        "image",
        "read the image header",
    )


def read_image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(H, W) of an image from its header (no decoding); ImageReadError naming the file if unreadable."""
    return read_image_header(path)[2]


class ImageSizeError(ValueError):
    """An image of a dataset has another size than the dataset's images (its first one)."""


def check_image_size(
    path: str | os.PathLike, size: Sequence[int], expected: Sequence[int], first: str | None = None
) -> None:
    """ImageSizeError naming ``path`` unless its (H, W) ``size`` is the dataset's ``expected`` one (that of
    its ``first`` image): one dataset is one camera, whose K and image size a trained network depends on."""
    if tuple(size) != tuple(expected):
        (h, w), (h0, w0) = size, expected
        where = f" (its first, {first})" if first else ""
        raise ImageSizeError(
            f"{path}: image is {w}x{h} (WxH) but this dataset's images are {w0}x{h0}{where}; expected one "
            "image size per dataset"
        )


def image_header_ok(path: str | os.PathLike) -> bool:
    """Cheap validity check (header only, no decoding) used when a dataset is built with skip_bad."""
    try:
        _read(path, lambda im: im.verify(), "image", "verify the image")
        return True
    except (OSError, ValueError):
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
        check_image_size(path, image.shape[:2], self.image_size, self._record_path(self._records[0]))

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


def whole_image_sample(
    image_path: Path, R: np.ndarray, t: np.ndarray, K: np.ndarray, scene_id: int, obj_id: int, **extra
) -> dict:
    """The sample of a whole image numbered in its file name, without a mask (the camera-pose datasets)."""
    im_id = number_in_name(image_path)
    return pose_sample(read_rgb(image_path), R, t, K, None, scene_id, im_id, obj_id, image_path, **extra)
