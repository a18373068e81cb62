"""Poses for images without ground truth, from a trained checkpoint."""

from __future__ import annotations

import re
import time
from collections.abc import Iterable, Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def read_image_checked(path: str | Path, expected_size: Sequence[int] | None = None) -> np.ndarray:
    """An RGB uint8 (H, W, 3) image; another channel count or size than ``expected_size`` (H, W) raises."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image not found")
    try:
        with Image.open(path) as im:
            mode, size = im.mode, (im.height, im.width)
            if mode != "RGB":
                bands = len(im.getbands())
                raise ValueError(
                    f"{path}: image has {bands} channel(s) (mode {mode}); the model expects 3-channel "
                    "RGB images"
                )
            image = np.asarray(im, dtype=np.uint8).copy()
    except (UnidentifiedImageError, OSError) as exc:
        raise ValueError(f"{path}: cannot decode the image ({exc})") from exc
    if expected_size is not None and tuple(size) != tuple(int(s) for s in expected_size):
        raise ValueError(
            f"{path}: image is {size[1]}x{size[0]} (WxH) but the checkpoint was trained on "
            f"{expected_size[1]}x{expected_size[0]} images from a camera with the K stored in it; "
            "translations "
            "would be wrong. Resize/crop consistently with the training camera first."
        )
    return image


def collect_images(inputs: Iterable[str | Path]) -> list[Path]:
    """Image files from files and directories (directories: their images, sorted, not recursive)."""
    paths: list[Path] = []
    for item in inputs:
        item = Path(item)
        if item.is_dir():
            found = sorted(p for p in item.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise FileNotFoundError(f"{item}: directory without images ({', '.join(IMAGE_SUFFIXES)})")
            paths.extend(found)
        elif item.is_file():
            paths.append(item)
        else:
            raise FileNotFoundError(f"{item}: no such image file or directory")
    if not paths:
        raise ValueError("no input images given")
    return paths


class PosePredictor:
    """A loaded checkpoint that maps RGB images to (R, t) in the training data's unit (BOP: mm).

    Args:
        checkpoint: ``.safetensors`` model, Lightning ``.ckpt`` (loaded safely), or a run directory.
        device: torch device.
    """

    def __init__(self, checkpoint: str | Path, device: str | torch.device = "cpu"):
        from cov2pose.engine.checkpoint import load_pose_model
        from cov2pose.engine.datamodule import make_transform
        from cov2pose.engine.device import resolve_device

        self.device = resolve_device(device)
        self.model, self.card = load_pose_model(checkpoint, map_location=self.device)
        self.normalizer = self.card.translation_normalizer()
        self.input_size = self.card.input_size
        self.image_size = self.card.image_size
        self.transform = make_transform(self.model.backbone, self.input_size, train=False)
        self.obj_id = self.card.obj_id
        self.K = None if self.card.K is None else np.asarray(self.card.K, dtype=np.float64)

    def to_input(self, image: np.ndarray) -> torch.Tensor:
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"image: expected an RGB uint8 array (H, W, 3), got {image.dtype} {image.shape}")
        return self.transform({"image": image})["image"]

    @torch.no_grad()
    def predict_poses(self, images: torch.Tensor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(B, 3, H, W) normalised inputs -> R (B, 3, 3), t (B, 3) as float64 numpy, and valid (B,) bool:
        False where R is the fallback rotation of a degenerate 6D output (see ``cov2pose.pose.valid_6d``)."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images: expected (B, 3, H, W), got {tuple(images.shape)}")
        if tuple(images.shape[-2:]) != self.input_size:
            raise ValueError(f"images: expected input size {self.input_size}, got {tuple(images.shape[-2:])}")
        out = self.model(images.to(self.device))
        R = out["R"].double().cpu().numpy()
        t = self.normalizer.denormalize(out["t"].double().cpu().numpy())
        return R, t, out["valid"].cpu().numpy()

    def predict_tensor(self, images: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """(B, 3, H, W) normalised inputs -> R (B, 3, 3), t (B, 3) as float64 numpy (see predict_poses)."""
        return self.predict_poses(images)[:2]

    def predict_images(self, images: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        return self.predict_tensor(torch.stack([self.to_input(im) for im in images]))

    def box_corners(self) -> np.ndarray | None:
        from cov2pose.viz import box_corners_from_models_info

        box = self.card.box
        return box_corners_from_models_info(box) if box else None


def _image_id(path: Path, index: int) -> int:
    """The number in a BOP-style file name (``000123.png`` -> 123), else the running index."""
    match = re.fullmatch(r"0*(\d+)", path.stem)
    return int(match.group(1)) if match else index


def predict(
    checkpoint: str | Path,
    inputs: Iterable[str | Path],
    out_csv: str | Path,
    vis_dir: str | Path | None = None,
    batch_size: int = 8,
    device: str = "cpu",
    progress: bool = True,
    overwrite: bool = False,
) -> list[dict[str, Any]]:
    """Predict every image's pose; write a BOP19 results CSV (scene_id 0, im_id from the file name).

    ``out_csv`` must not be an input; an existing one is replaced only with ``overwrite``. ``vis_dir`` must
    be new, empty or an earlier ``predict`` picture folder. A pose whose rotation is the fallback of a
    degenerate 6D output has score 0 (``row["valid"]`` False).
    """
    from tqdm.auto import tqdm

    from cov2pose._files import check_output_dir, check_output_file, writing_into
    from cov2pose._typed_config import check_int
    from cov2pose.data.results import write_results_csv

    check_int("--batch-size", batch_size, 1)
    inputs = list(inputs)
    paths = collect_images(inputs)
    check_output_file(out_csv, [*inputs, *paths], overwrite=overwrite, input_suffixes=IMAGE_SUFFIXES)
    if vis_dir is not None:
        check_output_dir(vis_dir, "predict", what="--vis")
    predictor = PosePredictor(checkpoint, device=device)
    # check every image before the first forward pass: a bad one late in the list should not cost a long run
    for path in paths:
        _check_header(path, predictor.image_size)
    rows: list[dict[str, Any]] = []
    with nullcontext() if vis_dir is None else writing_into(vis_dir, "predict", what="--vis"):
        batches = range(0, len(paths), batch_size)
        for start in tqdm(batches, desc="predict", unit="batch", disable=not progress):
            rows += _predict_chunk(predictor, paths[start : start + batch_size], start, vis_dir)
        write_results_csv(out_csv, rows)
    return rows


def _predict_chunk(predictor: PosePredictor, chunk: list[Path], start: int, vis_dir) -> list[dict[str, Any]]:
    """The results rows of a batch of images (``start``: the index of its first), and their pictures."""
    images = [read_image_checked(p, predictor.image_size) for p in chunk]
    tic = time.perf_counter()
    R, t, valid = predictor.predict_poses(torch.stack([predictor.to_input(im) for im in images]))
    per_image = (time.perf_counter() - tic) / len(chunk)
    rows = [
        {
            "scene_id": 0,
            "im_id": _image_id(path, start + i),
            "obj_id": predictor.obj_id,
            "score": float(valid[i]),  # 0: a fallback rotation, not an estimate
            "R": R[i],
            "t": t[i],
            "time": per_image,
            "image_path": str(path),
            "valid": bool(valid[i]),
        }
        for i, path in enumerate(chunk)
    ]
    corners = predictor.box_corners()
    if vis_dir is not None and corners is not None and predictor.K is not None:
        from cov2pose.viz import save_pose_visualisation

        for i, path in enumerate(chunk):
            name = Path(vis_dir) / f"{path.stem}_obj{predictor.obj_id:06d}.png"
            save_pose_visualisation(
                name, images[i], predictor.K, corners, R[i], t[i], label=f"obj {predictor.obj_id}"
            )
    return rows


def _check_header(path: Path, expected_size) -> None:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            mode, size = im.mode, (im.height, im.width)
            bands = len(im.getbands())
    except (UnidentifiedImageError, OSError) as exc:
        raise ValueError(f"{path}: cannot read the image ({exc})") from exc
    if mode != "RGB":
        raise ValueError(
            f"{path}: image has {bands} channel(s) (mode {mode}); the model expects 3-channel RGB images"
        )
    if expected_size is not None and tuple(size) != tuple(int(s) for s in expected_size):
        raise ValueError(
            f"{path}: image is {size[1]}x{size[0]} (WxH) but the checkpoint was trained on "
            f"{expected_size[1]}x{expected_size[0]} images; translations would be wrong"
        )
