"""Poses for images without ground truth, from a trained checkpoint."""

from __future__ import annotations

import re
import time
from collections.abc import Iterable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cov2pose.engine.model_card import ModelCard
from cov2pose.pose import TranslationNormalizer

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _check_size(path, size, expected_size) -> None:
    if expected_size is not None and tuple(size) != tuple(int(s) for s in expected_size):
        raise ValueError(
            f"{path}: image is {size[1]}x{size[0]} (WxH) but the checkpoint was trained on "
            f"{expected_size[1]}x{expected_size[0]} images from a camera with the K stored in it; "
            "translations would be wrong. Resize/crop consistently with the training camera first."
        )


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
        elif item.is_symlink():  # is_dir and is_file say False for a link loop or a dangling link
            raise FileNotFoundError(f"{item}: a symbolic link that leads to no file (a loop, or dangling)")
        else:
            raise FileNotFoundError(f"{item}: no such image file or directory")
    if not paths:
        raise ValueError("no input images given")
    return paths


@dataclass(frozen=True)
class BatchPoses:
    """The poses of a batch of B images, in the training data's unit (BOP: mm).

    R (B, 3, 3) and t (B, 3) float64; valid (B,) bool, False where R is the fallback rotation of a degenerate
    6D output (see ``cov2pose.pose.valid_6d``); seconds_per_image: the time from the given images to the
    poses, over B. Unpacks as ``R, t, valid``.
    """

    R: np.ndarray
    t: np.ndarray
    valid: np.ndarray
    seconds_per_image: float

    def __iter__(self):
        return iter((self.R, self.t, self.valid))


class PosePredictor:
    """A loaded checkpoint that maps RGB images to (R, t) in the training data's unit (BOP: mm): the one
    inference path of evaluate, predict and export's eager reference.

    Args:
        checkpoint: ``.safetensors`` model, Lightning ``.ckpt`` (loaded safely), or a run directory.
        device: torch device.
    """

    def __init__(self, checkpoint: str | Path, device: str | torch.device = "cpu"):
        from cov2pose.engine.checkpoint import load_pose_model
        from cov2pose.engine.training.device import resolve_device

        device = resolve_device(device)
        model, card = load_pose_model(checkpoint, map_location=device)
        self._bind(model, card.translation_normalizer(), card)

    @classmethod
    def of_network(
        cls, model, normalizer: TranslationNormalizer, card: ModelCard | None = None
    ) -> PosePredictor:
        """The predictor of a network already in memory (in eval mode, on its device) and its normaliser;
        without a card the images' size is not checked and predict's pictures have no box."""
        predictor = cls.__new__(cls)
        predictor._bind(model, normalizer, card)
        return predictor

    def _bind(self, model, normalizer: TranslationNormalizer, card: ModelCard | None) -> None:
        from cov2pose.engine.training.datamodule import make_transform

        self.model, self.card, self.normalizer = model, card, normalizer
        self.device = next(model.parameters()).device
        self.input_size = tuple(card.input_size if card else model.input_size)
        self.image_size = card.image_size if card else None
        self.transform = make_transform(model.backbone, self.input_size, train=False)
        self.obj_id = card.obj_id if card else None
        self.K = None if card is None or card.K is None else np.asarray(card.K, dtype=np.float64)

    def to_input(self, image: np.ndarray) -> torch.Tensor:
        """A uint8 RGB (H, W, 3) image at the training camera's size -> the network input (3, h, w)."""
        if (
            not isinstance(image, np.ndarray)
            or image.dtype != np.uint8
            or image.ndim != 3
            or image.shape[2] != 3
        ):
            got = f"{getattr(image, 'dtype', type(image).__name__)} {getattr(image, 'shape', '')}"
            raise ValueError(f"image: expected an RGB uint8 array (H, W, 3), got {got}")
        _check_size("image", image.shape[:2], self.image_size)
        return self.transform({"image": image})["image"]

    @torch.no_grad()
    def predict_poses(self, images: torch.Tensor | np.ndarray | Sequence[np.ndarray]) -> BatchPoses:
        """The poses of a batch: ``images`` either the normalised network inputs, a float (B, 3, h, w) tensor
        at ``input_size``, or uint8 RGB images at the training camera's size, a (B, H, W, 3) array or tensor
        or a sequence of (H, W, 3) arrays (each through :meth:`to_input`)."""
        tic = time.perf_counter()
        x = self._network_input(images)
        out = self.model(x.to(self.device))
        R = out["R"].double().cpu().numpy()
        t = self.normalizer.denormalize(out["t"].double().cpu().numpy())
        valid = out["valid"].cpu().numpy()
        return BatchPoses(R, t, valid, (time.perf_counter() - tic) / len(x))

    def _network_input(self, images) -> torch.Tensor:
        if isinstance(images, torch.Tensor) and images.is_floating_point():
            if images.ndim != 4 or images.shape[1] != 3:
                raise ValueError(f"images: expected (B, 3, H, W), got {tuple(images.shape)}")
            if tuple(images.shape[-2:]) != self.input_size:
                raise ValueError(
                    f"images: expected input size {self.input_size}, got {tuple(images.shape[-2:])}"
                )
            return images
        if isinstance(images, torch.Tensor):
            images = images.cpu().numpy()
        if len(images) == 0:
            raise ValueError("images: an empty batch")
        return torch.stack([self.to_input(image) for image in images])

    def box_corners(self) -> np.ndarray | None:
        from cov2pose.viz import box_corners_from_models_info

        box = self.card.box if self.card else None
        return box_corners_from_models_info(box) if box else None


def image_ids(paths: Sequence[Path]) -> list[int]:
    """The results' im_id of each image: the number of a BOP-style file name (``000123.png`` -> 123); the
    other names get the numbers after the largest of those, in order, so no two images share an id.
    Two BOP-style names of one number (``a/000001.png``, ``b/000001.png``) raise naming both files."""
    numbered = [re.fullmatch(r"0*(\d+)", path.stem) for path in paths]
    ids = [int(m.group(1)) if m else None for m in numbered]
    first: dict[int, Path] = {}
    for path, im_id in zip(paths, ids, strict=True):
        if im_id is not None and first.setdefault(im_id, path) != path:
            raise ValueError(
                f"{first[im_id]} and {path}: both would be im_id {im_id} in the results (scene 0); "
                "predict them separately, or rename one"
            )
    following = iter(range(max(first, default=-1) + 1, 2**63))
    return [im_id if im_id is not None else next(following) for im_id in ids]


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
    """Predict every image's pose; write a BOP19 results CSV (scene_id 0, im_id: :func:`image_ids`).

    ``out_csv`` must not be an input; an existing one is replaced only with ``overwrite``. ``vis_dir`` must
    be new, empty or an earlier ``predict`` picture folder. A pose whose rotation is the fallback of a
    degenerate 6D output has score 0 (``row["valid"]`` False).
    """
    from tqdm.auto import tqdm

    from cov2pose._files import check_output_dir, check_output_file, writing_into
    from cov2pose._typed_config import check_int
    from cov2pose.data.results import write_results_csv

    check_int("--batch-size", batch_size, 1)
    from cov2pose.engine.checkpoint import resolve_checkpoint

    inputs = list(inputs)
    paths = collect_images(inputs)
    ids = image_ids(paths)
    given = [*inputs, *paths, resolve_checkpoint(checkpoint)]  # an input is never an output
    check_output_file(out_csv, given, overwrite=overwrite, input_suffixes=IMAGE_SUFFIXES)
    if vis_dir is not None:
        check_output_dir(vis_dir, "predict", what="--vis")
    predictor = PosePredictor(checkpoint, device=device)
    # check every image before the first forward pass: a bad one late in the list should not cost a long run
    for path in paths:
        _check_header(path, predictor.image_size)
    rows: list[dict[str, Any]] = []
    with nullcontext() if vis_dir is None else writing_into(vis_dir, "predict", what="--vis") as staging:
        batches = range(0, len(paths), batch_size)
        for start in tqdm(batches, desc="predict", unit="batch", disable=not progress):
            chunk = slice(start, start + batch_size)
            rows += _predict_chunk(predictor, paths[chunk], ids[chunk], staging)
        write_results_csv(out_csv, rows)
    return rows


def _predict_chunk(
    predictor: PosePredictor, chunk: list[Path], ids: list[int], vis_dir
) -> list[dict[str, Any]]:
    """The results rows of a batch of images (``ids``: their im_id), and their pictures."""
    from cov2pose.data.base import read_rgb

    images = [read_rgb(p) for p in chunk]  # its size checked by to_input (and every header before)
    poses = predictor.predict_poses(images)
    R, t, valid = poses
    rows = [
        {
            "scene_id": 0,
            "im_id": ids[i],
            "obj_id": predictor.obj_id,
            "score": float(valid[i]),  # 0: a fallback rotation, not an estimate
            "R": R[i],
            "t": t[i],
            "time": poses.seconds_per_image,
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
    """The colour-mode and size checks of a decoded image from the file's header alone (no decoding)."""
    from cov2pose.data.base import check_colour_mode, read_image_header

    mode, bands, size = read_image_header(path)
    check_colour_mode(path, mode, bands)
    _check_size(path, size, expected_size)
