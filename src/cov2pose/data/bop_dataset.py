"""Torch Dataset over one target object of a BOP dataset (the paper trains one model per object)."""

from __future__ import annotations

import os
from collections.abc import Callable, Collection, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from torch.utils.data import Subset

from cov2pose.data.base import ImageSizeError, PoseSampleDataset, pose_sample, read_mask, read_rgb
from cov2pose.data.bop_io import GTInstance, Scene, list_scene_ids, load_scene, load_test_targets


@dataclass(frozen=True)
class _Record:
    scene: Scene
    instance: GTInstance
    image_path: Path


def default_min_visib_fract(split: str) -> float:
    """0.0 for test splits (evaluate every annotated instance), 0.1 for training and validation splits."""
    return 0.0 if split.startswith("test") else 0.1


class BOPObjectDataset(PoseSampleDataset):
    """Every annotated instance of ``obj_id`` in one or more BOP splits, one sample per instance.

    Args:
        root: dataset root (the folder holding ``models/`` and the split folders, e.g. ``.../lmo``).
        split: split folder name (``train``, ``train_pbr``, ``train_real``, ``val``, ``test``...) or a
            sequence of them, concatenated in order (YCB-V: ``("train_real", "train_pbr")``).
        obj_id: the BOP object id.
        min_visib_fract: keep instances with ``visib_fract >= min_visib_fract``; None picks 0.0 for test
            splits and 0.1 otherwise (:func:`default_min_visib_fract`).
        targets_only: keep only the instances listed in ``ROOT/test_targets_bop19.json`` (at most
            ``inst_count`` per image and object, highest visible fraction first).
        transform: callable on the sample dict (see :mod:`cov2pose.data.transforms`).
        skip_bad: drop and count unreadable or missing images instead of raising.
        images: optional collection of ``(scene_id, im_id)`` to restrict to (e.g. a published image list).
        progress: show a tqdm bar over the scenes while the annotation files are read.

    Raises FileNotFoundError / BOPFormatError for a missing or malformed file, naming it, and ValueError when
    no instance is left.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        split: str | Sequence[str],
        obj_id: int,
        min_visib_fract: float | None = None,
        targets_only: bool = False,
        transform: Callable[[dict], dict] | None = None,
        skip_bad: bool = False,
        images: Collection[tuple[int, int]] | None = None,
        progress: bool = False,
    ):
        super().__init__(transform=transform, skip_bad=skip_bad)
        self.root = Path(root)
        self.splits = (split,) if isinstance(split, str) else tuple(split)
        if not self.splits:
            raise ValueError("split: expected a split name or a non-empty sequence of split names")
        self.obj_id = int(obj_id)
        self.targets_only = bool(targets_only)
        targets = load_test_targets(self.root) if targets_only else None
        wanted = None if images is None else {(int(s), int(i)) for s, i in images}
        self.min_visib_fract: dict[str, float] = {}
        for name in self.splits:
            threshold = default_min_visib_fract(name) if min_visib_fract is None else float(min_visib_fract)
            self.min_visib_fract[name] = threshold
            self._records.extend(self._collect(name, threshold, targets, wanted, progress))
        if skip_bad:
            self._drop_unreadable()
        if not self._records:
            raise ValueError(
                f"{self.root}: no usable annotated instance of object {self.obj_id} "
                f"in split(s) {list(self.splits)} "
                f"(min_visib_fract={self.min_visib_fract}, targets_only={targets_only}, "
                f"skipped images={self.num_skipped})"
            )

    def _collect(self, split: str, threshold: float, targets, wanted, progress: bool) -> list[_Record]:
        split_dir = self.root / split
        records = []
        scene_ids: Iterable[int] = list_scene_ids(split_dir)
        if progress:
            from tqdm import tqdm

            scene_ids = tqdm(scene_ids, desc=f"{split} obj {self.obj_id}", unit="scene")
        for scene_id in scene_ids:
            scene = load_scene(split_dir / f"{scene_id:06d}", obj_id=self.obj_id)
            chosen = [
                inst
                for inst in scene.instances
                if inst.obj_id == self.obj_id
                and inst.visib_fract >= threshold
                and (wanted is None or (scene_id, inst.im_id) in wanted)
            ]
            if targets is not None:
                chosen = _restrict_to_targets(chosen, scene_id, self.obj_id, targets)
            for inst in chosen:
                path = scene.image_path(inst.im_id)
                if path is None:
                    missing = scene.scene_dir / "rgb" / f"{inst.im_id:06d}.png"
                    if not self.skip_bad:
                        raise FileNotFoundError(
                            f"{missing}: image not found; expected rgb/ (or gray/) "
                            f"{inst.im_id:06d}.png or .jpg "
                            f"for the annotation in {scene.scene_dir / 'scene_gt.json'}"
                        )
                    self.skipped_paths.append(str(missing))
                    continue
                records.append(_Record(scene, inst, path))
        return records

    def _load(self, record: _Record) -> dict:
        image = read_rgb(record.image_path)
        self._check_image_size(image, record.image_path)  # before the mask is compared with it
        mask_path = record.scene.mask_visib_path(record.instance.im_id, record.instance.gt_id)
        mask = read_mask(mask_path) if mask_path.is_file() else None
        if mask is not None and mask.shape != image.shape[:2]:
            raise ImageSizeError(
                f"{mask_path}: mask is {mask.shape[1]}x{mask.shape[0]} (WxH) but its image "
                f"{record.image_path} is {image.shape[1]}x{image.shape[0]}; expected the image's size"
            )
        inst = record.instance
        return pose_sample(
            image,
            inst.R,
            inst.t,
            record.scene.cam_K[inst.im_id],
            mask,
            scene_id=record.scene.scene_id,
            im_id=inst.im_id,
            obj_id=inst.obj_id,
            image_path=record.image_path,
            gt_id=inst.gt_id,
            visib_fract=inst.visib_fract,
        )

    def keys(self) -> list[tuple[int, int, int]]:
        """``(scene_id, im_id, gt_id)`` of every sample, in order (cheap: no image is read)."""
        return [(r.scene.scene_id, r.instance.im_id, r.instance.gt_id) for r in self._records]

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """All ground-truth rotations (M, 3, 3) and translations (M, 3) in mm, without reading images."""
        R = np.stack([r.instance.R for r in self._records])
        t = np.stack([r.instance.t for r in self._records])
        return R, t


def _restrict_to_targets(chosen: list[GTInstance], scene_id: int, obj_id: int, targets) -> list[GTInstance]:
    by_image: dict[int, list[GTInstance]] = {}
    for inst in chosen:
        by_image.setdefault(inst.im_id, []).append(inst)
    kept = []
    for im_id, insts in sorted(by_image.items()):
        count = targets.get((scene_id, im_id), {}).get(obj_id, 0)
        kept.extend(sorted(insts, key=lambda i: -i.visib_fract)[:count])
    return sorted(kept, key=lambda i: (i.im_id, i.gt_id))


def train_val_indices(n: int, val_fraction: float = 0.1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Seeded random split of ``range(n)`` into sorted train and validation index arrays."""
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction={val_fraction}: expected a number strictly between 0 and 1")
    if n < 2:
        raise ValueError(f"n={n}: a train/validation split needs at least 2 samples")
    n_val = min(max(1, int(round(n * val_fraction))), n - 1)
    order = np.random.default_rng(seed).permutation(n)
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def train_val_split(dataset, val_fraction: float = 0.1, seed: int = 0) -> tuple[Subset, Subset]:
    """The paper's 90/10 train/validation split of a dataset, as two ``torch.utils.data.Subset``.

    To give the two parts different transforms, build two datasets and index them with
    :func:`train_val_indices` instead.
    """
    train_idx, val_idx = train_val_indices(len(dataset), val_fraction, seed)
    return Subset(dataset, train_idx.tolist()), Subset(dataset, val_idx.tolist())
