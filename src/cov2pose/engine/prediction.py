"""Poses for images without ground truth, from a trained checkpoint."""

from __future__ import annotations

import re
import time
from collections.abc import Iterable, Sequence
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
        from cov2pose.pose import TranslationNormalizer

        self.model, self.meta = load_pose_model(checkpoint, map_location=device)
        self.device = torch.device(device)
        self.normalizer = TranslationNormalizer.from_dict(self.meta["normalizer"])
        self.input_size = tuple(self.meta["input_size"])
        self.image_size = tuple(self.meta["image_size"]) if self.meta.get("image_size") else None
        self.transform = make_transform(self.model.backbone, self.input_size, train=False)
        self.obj_id = int(self.meta.get("obj_id", 0))
        self.K = np.asarray(self.meta["K"], dtype=np.float64) if self.meta.get("K") else None

    def to_input(self, image: np.ndarray) -> torch.Tensor:
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"image: expected an RGB uint8 array (H, W, 3), got {image.dtype} {image.shape}")
        return self.transform({"image": image})["image"]

    @torch.no_grad()
    def predict_tensor(self, images: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """(B, 3, H, W) normalised inputs -> R (B, 3, 3), t (B, 3) as float64 numpy."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images: expected (B, 3, H, W), got {tuple(images.shape)}")
        if tuple(images.shape[-2:]) != self.input_size:
            raise ValueError(f"images: expected input size {self.input_size}, got {tuple(images.shape[-2:])}")
        out = self.model(images.to(self.device))
        R = out["R"].double().cpu().numpy()
        t = self.normalizer.denormalize(out["t"].double().cpu().numpy())
        return R, t

    def predict_images(self, images: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        return self.predict_tensor(torch.stack([self.to_input(im) for im in images]))

    def box_corners(self) -> np.ndarray | None:
        from cov2pose.viz import box_corners_from_models_info

        box = (self.meta.get("model_info") or {}).get("box")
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
) -> list[dict[str, Any]]:
    """Predict every image's pose; write a BOP19 results CSV (scene_id 0, im_id from the file name)."""
    from tqdm.auto import tqdm

    from cov2pose.data.results import write_results_csv

    paths = collect_images(inputs)
    predictor = PosePredictor(checkpoint, device=device)
    # check every image before the first forward pass: a bad one late in the list should not cost a long run
    for path in paths:
        _check_header(path, predictor.image_size)
    rows: list[dict[str, Any]] = []
    corners = predictor.box_corners()
    if vis_dir is not None:
        Path(vis_dir).mkdir(parents=True, exist_ok=True)
    for start in tqdm(range(0, len(paths), batch_size), desc="predict", unit="batch", disable=not progress):
        chunk = paths[start : start + batch_size]
        images = [read_image_checked(p, predictor.image_size) for p in chunk]
        tic = time.perf_counter()
        R, t = predictor.predict_images(images)
        per_image = (time.perf_counter() - tic) / len(chunk)
        for i, path in enumerate(chunk):
            rows.append(
                {
                    "scene_id": 0,
                    "im_id": _image_id(path, start + i),
                    "obj_id": predictor.obj_id,
                    "score": 1.0,
                    "R": R[i],
                    "t": t[i],
                    "time": per_image,
                    "image_path": str(path),
                }
            )
            if vis_dir is not None and corners is not None and predictor.K is not None:
                from cov2pose.viz import save_pose_visualisation

                save_pose_visualisation(
                    Path(vis_dir) / f"{path.stem}_obj{predictor.obj_id:06d}.png",
                    images[i],
                    predictor.K,
                    corners,
                    R[i],
                    t[i],
                    label=f"obj {predictor.obj_id}",
                )
    write_results_csv(out_csv, rows)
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
