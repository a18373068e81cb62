"""Feature caching speed (images / s) against the extraction batch size, for the demo's and the benchmark's
frozen prefix (``data.cache_batch_size``).

    OMP_NUM_THREADS=2 python benchmarks/bench_feature_cache.py [--images 128] [--batches 1 2 4 8 16 32]

Runs ``cov2pose.models.features.extract_features`` (what ``data.cache_features`` runs once per image) over
random images at the config's input size through the frozen prefix of its backbone split (random
initialisation: the speed does not depend on the weights or the pixels). The ratio column is each batch
size's images/s over a batch of 32 (the demo's training batch, which the cache used before), measured in
the same run. On the 2-core sandbox the early stages' activations at 256 x 192 (16 x 96 x 128 floats per
image after the stem) fit the CPU's caches only for a few images at a time.
"""

from __future__ import annotations

import argparse
import time

import torch
from torch.utils.data import Dataset


class RandomImages(Dataset):
    def __init__(self, count: int, size: tuple[int, int]):
        self.images = torch.randn(count, 3, *size)

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, index: int) -> dict:
        return {"image": self.images[index]}


def images_per_second(config_name: str, images: int, batches: list[int]) -> dict[int, float]:
    from cov2pose.engine.config import load_config
    from cov2pose.engine.training.backbone_split import BackboneSplit
    from cov2pose.models import build_model
    from cov2pose.models.features import extract_features

    cfg = load_config(config_name)
    model = build_model(cfg.model.network().without_downloads())
    split = BackboneSplit(model.backbone, cfg.model.trainable_stages)
    split.freeze_prefix()
    dataset = RandomImages(images, cfg.model.input_size)
    extract_features(split.prefix, dataset, batch_size=4, indices=range(8), progress=False)  # warm-up
    speeds = {}
    for batch in batches:
        tic = time.perf_counter()
        extract_features(split.prefix, dataset, batch_size=batch, progress=False)
        speeds[batch] = images / (time.perf_counter() - tic)
    return speeds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=128)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32])
    parser.add_argument("--configs", nargs="+", default=["demo", "benchmark"])
    args = parser.parse_args()
    torch.manual_seed(0)
    batches = sorted(set(args.batches) | {32})
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {args.images} images per row")
    print(f"{'config':10s} {'batch':>5s} {'img/s':>8s} {'vs 32':>6s}")
    for name in args.configs:
        speeds = images_per_second(name, args.images, batches)
        for batch in batches:
            print(f"{name:10s} {batch:5d} {speeds[batch]:8.1f} {speeds[batch] / speeds[32]:6.2f}")


if __name__ == "__main__":
    main()
