"""Data for training one object: the seeded 90/10 split, the translation normaliser, optional cached features.

Everything that reads annotation files happens in :class:`PoseDataModule`'s constructor, so a bad dataset
(missing K, an object without instances, images of the wrong kind) fails before a network is built. Image
decoding happens lazily in the data loaders.

With ``data.cache_features`` (frozen backbone only) the backbone runs once per training / validation image
(without augmentation) in ``prepare_data`` and the head trains on the stored features: the same network and
loss, a fraction of the cost on a CPU.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Subset

from cov2pose.engine.config import DataConfig
from cov2pose.pose import TranslationNormalizer


def check_data_root(root: str | Path | None, option: str = "data.root") -> Path:
    """``root`` as a Path; a one-line error unless the dataset folder ``root`` (given as ``option``) is set
    and a directory."""
    if root is None:
        raise ValueError(f"{option} is not set: pass {option}=/path/to/dataset on the command line")
    if not Path(root).is_dir():
        raise FileNotFoundError(f"{option}={root}: no such directory")
    return Path(root)


def build_dataset(data: DataConfig, splits: str | Sequence[str], obj_id: int, transform=None, test=False):
    """The dataset of one object for ``splits`` as ``data.kind`` reads it (``test``: every instance)."""
    root = check_data_root(data.root)
    if data.kind == "bop":
        from cov2pose.data.bop import BOPObjectDataset

        return BOPObjectDataset(
            root,
            splits,
            obj_id,
            min_visib_fract=0.0 if test else data.min_visib_fract,
            targets_only=data.targets_only and test,
            transform=transform,
        )
    split = splits if isinstance(splits, str) else splits[0]
    if data.kind == "cambridge":
        from cov2pose.data.cambridge import CambridgeLandmarksDataset

        scene_root = root / data.scene if data.scene else root
        return CambridgeLandmarksDataset(scene_root, split=split, transform=transform)
    from cov2pose.data.speedplus import SpeedPlusDataset

    return SpeedPlusDataset(root, split=split, transform=transform)


def make_transform(backbone, input_size, train: bool, seed: int | None = None):
    """Resize + the backbone's own input normalisation (+ photometric augmentation when ``train``)."""
    from cov2pose.data.transforms import PhotometricAugmentation, PoseTransform

    augmentation = PhotometricAugmentation(seed=seed) if train else None
    return PoseTransform(tuple(input_size), augmentation, mean=backbone.mean, std=backbone.std)


def first_sample_info(dataset) -> dict[str, Any]:
    """K, original image size and path of the first sample (decodes one image)."""
    transform, dataset.transform = dataset.transform, None
    try:
        sample = dataset[0]
    finally:
        dataset.transform = transform
    K = np.asarray(
        sample.get("K") if sample.get("K") is not None else np.full((3, 3), np.nan), dtype=np.float64
    )
    image = sample["image"]
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        shape = getattr(image, "shape", None)
        raise ValueError(f"{sample.get('image_path')}: expected an RGB image (H, W, 3), got shape {shape}")
    return {
        "K": K,
        "orig_size": [int(image.shape[0]), int(image.shape[1])],
        "image_path": sample.get("image_path"),
    }


def check_intrinsics(K: np.ndarray, where: str) -> None:
    """A finite pinhole K with positive focal lengths, else ValueError naming ``where``."""
    from cov2pose.data.checks import intrinsics_problem

    problem = intrinsics_problem(K)
    if problem is not None:
        raise ValueError(f"{where}: no valid camera intrinsics K ({problem}; got {np.asarray(K).tolist()})")


class _DropKeys:
    """Transform wrapper that removes keys the training loop never uses (masks: large, varying size)."""

    def __init__(self, transform, keys=("mask",)):
        self.transform, self.keys = transform, keys

    def __call__(self, sample: dict) -> dict:
        sample = {k: v for k, v in sample.items() if k not in self.keys}
        return self.transform(sample) if self.transform is not None else sample


class CachedFeatureDataset(Dataset):
    """Samples with ``features`` (C, h, w) from a cache instead of an image: row ``rows[i]`` for sample i."""

    def __init__(self, features: torch.Tensor, rows: Sequence[int], R: np.ndarray, t: np.ndarray):
        self.features = features
        self.rows = torch.as_tensor(rows, dtype=torch.long)
        self.R = torch.as_tensor(R, dtype=torch.float32)
        self.t = torch.as_tensor(t, dtype=torch.float32)

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"features": self.features[self.rows[i]].float(), "R": self.R[i], "t": self.t[i]}


class EpochShuffleSampler(torch.utils.data.Sampler):
    """A random order drawn from (seed, epoch): a resumed run sees the same batches as an uninterrupted one.

    Lightning calls ``set_epoch`` at the start of every epoch, but only after the first ``iter()`` of a
    loader with workers, which already draws the order: ``epoch_of`` (the epoch Lightning is in), if given,
    is asked at each ``iter()`` instead, so that a run resumed at epoch e starts with epoch e's order. With
    ``keyed`` it yields ``(epoch, index)`` pairs, for a :class:`EpochKeyedSubset` that seeds each sample's
    augmentation with them.
    """

    def __init__(
        self, size: int, seed: int = 0, keyed: bool = False, epoch_of: Callable[[], int] | None = None
    ):
        self.size, self.seed, self.epoch, self.keyed = int(size), int(seed), 0, bool(keyed)
        self.epoch_of = epoch_of

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.size

    def __iter__(self):
        epoch = self.epoch if self.epoch_of is None else int(self.epoch_of())
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        order = torch.randperm(self.size, generator=generator).tolist()
        return iter([(epoch, i) for i in order] if self.keyed else order)


class EpochKeyedSubset(Dataset):
    """``Subset(dataset, indices)`` whose items may be asked for as ``(epoch, i)``: the augmentation of that
    sample is then drawn from (seed, epoch, i), so it does not depend on the worker that loads it nor on
    where a run was resumed. A plain index (DDP's sampler) uses the augmentation's own stream."""

    def __init__(self, dataset, indices: Sequence[int], augmentation):
        self.dataset, self.indices, self.augmentation = dataset, list(indices), augmentation

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, key):
        if isinstance(key, tuple):
            epoch, key = key
            if self.augmentation is not None:
                self.augmentation.seed_for((epoch, key))
        return self.dataset[self.indices[key]]


def _collate_cached(batch):
    return {k: torch.stack([b[k] for b in batch]) for k in batch[0]}


class PoseDataModule(pl.LightningDataModule):
    """Train / validation loaders for one object, and the translation normaliser of its training split.

    Args:
        data: the config's data section.
        obj_id: the object (ignored for camera-pose datasets).
        backbone: the network's backbone: its input normalisation, and its features with
            ``data.cache_features``.
        input_size, batch_size, seed: the network's input (H, W), the loaders' batch size, the split's seed.
        cache: the :class:`~cov2pose.engine.training.feature_cache.FeatureCache` of the frozen network
            (needed with ``data.cache_features``).
        split: a :class:`~cov2pose.engine.training.backbone_split.BackboneSplit` whose frozen prefix
            makes the cache.
    """

    def __init__(
        self,
        data: DataConfig,
        obj_id: int,
        backbone: torch.nn.Module,
        *,
        input_size: Sequence[int],
        batch_size: int,
        seed: int = 0,
        progress: bool = True,
        cache=None,
        split=None,
    ):
        super().__init__()
        self.data, self.obj_id, self.seed = data, int(obj_id), seed
        self.batch_size, self.progress = batch_size, progress
        self.backbone, self.split = backbone, split
        if data.cache_features and cache is None:
            raise ValueError("data.cache_features=true needs a FeatureCache of the frozen network")
        self.cache = cache
        train_tf = make_transform(backbone, input_size, train=data.augment, seed=seed)
        self.augmentation = train_tf.augmentation
        self.train_base = build_dataset(data, data.train_splits, obj_id, _DropKeys(train_tf))
        eval_tf = make_transform(backbone, input_size, train=False)
        self.eval_base = build_dataset(data, data.train_splits, obj_id, _DropKeys(eval_tf))
        self.train_idx, self.val_idx = self._split_indices()
        self.R_all, self.t_all = self.train_base.poses()
        self.normalizer = TranslationNormalizer().fit(self.t_all[self.train_idx], on_zero_range="unit")
        self.info = first_sample_info(self.train_base)
        if data.kind == "bop":
            check_intrinsics(self.info["K"], f"{self.info['image_path']} (scene_camera.json of {data.root})")
        self._cached: dict[str, Subset] = {}

    def _split_indices(self) -> tuple[list[int], list[int]]:
        """The seeded 90/10 train/validation split (train capped at ``data.max_train_images``)."""
        from cov2pose.data.bop import train_val_indices

        if len(self.train_base) < 2:
            raise ValueError(
                f"{self.data.root}: object {self.obj_id} has {len(self.train_base)} training instance(s) in "
                f"{list(self.data.train_splits)}; a train/validation split needs at least 2"
            )
        train_idx, val_idx = train_val_indices(len(self.train_base), self.data.val_fraction, self.seed)
        if self.data.max_train_images is not None:
            train_idx = train_idx[: self.data.max_train_images]
        return train_idx.tolist(), val_idx.tolist()

    # ------------------------------------------------------------------ cache
    def _cache_images(self) -> list[str]:
        """The images the cache covers: for BOP every image of the training splits (one cache serves all
        objects), otherwise the dataset's own."""
        if self.data.kind == "bop":
            from cov2pose.data.bop import split_image_paths

            # data.root is checked before (train's check_inputs); the infer branch's one check will narrow it
            return [str(p) for p in split_image_paths(self.data.root, self.data.train_splits)]  # type: ignore[arg-type]
        return self.eval_base.image_paths()

    def _cached_features(self) -> tuple[torch.Tensor, dict[str, int]]:
        from cov2pose.engine.training.feature_cache import CACHE_DTYPE, ImageListDataset
        from cov2pose.models.features import extract_features

        extractor = self.split.prefix if self.split is not None else self.backbone
        transform = self.eval_base.transform

        def compute(paths):
            images = ImageListDataset(paths, transform, image_size=self.train_base.image_size)
            if not self.progress:  # no bar: say what the next minutes are spent on, and how long it took
                print(f"caching backbone features of {len(paths)} images ...", file=sys.stderr, flush=True)
            tic = time.perf_counter()
            batch_size = self.data.cache_batch_size
            features = extract_features(
                extractor, images, batch_size, progress=self.progress, dtype=CACHE_DTYPE
            )
            if not self.progress:
                print(f"cached in {time.perf_counter() - tic:.0f} s", file=sys.stderr, flush=True)
            return features

        return self.cache.features(self._cache_images(), compute)

    def prepare_data(self) -> None:
        if self.data.cache_features:
            self._cached_features()

    def setup(self, stage: str | None = None) -> None:
        if not self.data.cache_features or self._cached:
            return
        features, row_of = self._cached_features()
        rows = [row_of[str(Path(p).resolve())] for p in self.eval_base.image_paths()]
        full = CachedFeatureDataset(features, rows, self.R_all, self.t_all)
        self._cached = {"train": Subset(full, self.train_idx), "val": Subset(full, self.val_idx)}

    # ---------------------------------------------------------------- loaders
    def _loader(self, part: str, shuffle: bool) -> DataLoader:
        from cov2pose.data.transforms import collate_samples

        dataset: Subset | EpochKeyedSubset
        if self._cached:
            dataset, collate = self._cached[part], _collate_cached
        elif part == "train":
            dataset = EpochKeyedSubset(self.train_base, self.train_idx, self.augmentation)
            collate = collate_samples
        else:
            dataset, collate = Subset(self.eval_base, self.val_idx), collate_samples
        workers = self.data.num_workers
        distributed = self.trainer is not None and self.trainer.world_size > 1
        sampler = None
        if shuffle and not distributed:  # under DDP Lightning installs its (epoch-seeded) DistributedSampler
            keyed = isinstance(dataset, EpochKeyedSubset)
            epoch_of = None if self.trainer is None else self._epoch_in_progress
            sampler = EpochShuffleSampler(len(dataset), self.seed, keyed=keyed, epoch_of=epoch_of)
            shuffle = False
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle,
            sampler=sampler,
            num_workers=workers,
            collate_fn=collate,
            persistent_workers=workers > 0,
            drop_last=False,
        )

    def _epoch_in_progress(self) -> int:
        """The epoch Lightning gives ``set_epoch`` (its processed count: a run resumed from the end of epoch
        e-1 reads e here, where ``current_epoch`` still reads e-1)."""
        # only called with a trainer; Lightning types its _ProcessedTracker as a _ReadyCompletedTracker
        return self.trainer.fit_loop.epoch_progress.current.processed  # type: ignore[union-attr]

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)
