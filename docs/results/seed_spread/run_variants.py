"""Seed-spread study of issue 16 section 2: the full model (SPD head) at the paper study's demo budget,
with candidate fixes as extra variants, through the product's ablation runner (one shared rendered
dataset and feature cache in OUT; resumable: finished runs are read back).

    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=src python docs/results/seed_spread/run_variants.py \
        --out /tmp/ss/study --seeds 0 1 2 --variants full

The base is the paper study's: ``--config demo synth.n_train=2000 trainer.max_epochs=3``.

``--head-init K`` separates the two things the seed draws: the SPD head's BiMap frames are redrawn
(Haar-uniform, from a generator seeded K) after the network is built, so ``--seeds`` then varies only the
split, the batch order and the augmentation (the study's runs go under VARIANT_head_initK).
``--head-init pca`` starts from a frame drawn from the data instead of a seed: the first BiMap takes the
leading eigenvectors of the mean spatial covariance of the first 256 training samples (through the network
as built: the pretrained backbone), the later ones the leading coordinates, so that the product frame spans
the mean covariance's top 4 eigenvectors (runs under VARIANT_head_initpca). ``--head-init dct``: the
same with the 2-D DCT basis of the feature grid, so that the product frame is the four smoothest spatial
weightings (constant, x ramp, y ramp, saddle), a frame known before any data or seed.
"""

from __future__ import annotations

import argparse

import torch
from torch.utils.data import default_collate

from cov2pose.engine.config import load_config
from cov2pose.engine.studies.ablation import STUDIES, Study, run_study
from cov2pose.engine.training import run as training_run
from cov2pose.spd.stiefel import Stiefel

VARIANTS = {
    "full": (),
    "full_trace": ("model.cov_normalize=trace",),
    "full_float32": ("model.head_dtype=float32",),
    "full_stiefel_lr1e-1": ("optim.stiefel_lr=1e-1",),
    "full_stiefel_lr3e-2": ("optim.stiefel_lr=3e-2",),
    "full_stiefel_lr3e-1": ("optim.stiefel_lr=3e-1",),
    "full_warmup10": ("optim.warmup_fraction=0.1",),
    # the Riemannian step is a plain gradient step: a cap on the gradient's norm caps it (RECIPE section 6)
    "full_clip10": ("optim.gradient_clip_val=10",),
    # Riemannian Adam on the BiMaps: each step ~stiefel_lr long in Frobenius norm (spd/optim.py)
    "full_radam3e-2": ("optim.stiefel_method=adam", "optim.stiefel_lr=3e-2"),
    "full_radam1e-1": ("optim.stiefel_method=adam", "optim.stiefel_lr=1e-1"),
    "B_channel_covariance": STUDIES["paper"].variants["B_channel_covariance"],
}
BASE = ["synth.n_train=2000", "trainer.max_epochs=3", "trainer.progress_bar=false"]


def replace_head_frames(initialise) -> None:
    """Make every network the study builds start from ``initialise(model, split, cfg)``'s BiMap frames."""
    build = training_run.build_network

    def build_with_frames(cfg):
        model, split = build(cfg)
        with torch.no_grad():
            initialise(model, split, cfg)
        return model, split

    training_run.build_network = build_with_frames


def haar_frames(seed: int):
    """Every BiMap redrawn Haar-uniformly from a generator seeded ``seed``, whatever the run's seed."""

    def initialise(model, split, cfg) -> None:
        generator = torch.Generator().manual_seed(seed)
        for layer in model.head.spdnet.bimap_layers:
            w = layer.weight
            w.copy_(Stiefel().random(*w.shape, dtype=w.dtype, generator=generator))

    return initialise


def set_leading_frame(model, basis: torch.Tensor) -> None:
    """First BiMap: basis' leading columns (N, n_1); later BiMaps: the leading coordinates, so that the
    product frame is basis' first 4 columns."""
    for i, layer in enumerate(model.head.spdnet.bimap_layers):
        n_in, n_out = layer.weight.shape
        start = basis[:, :n_out] if i == 0 else torch.eye(n_in, n_out, dtype=torch.float64)
        layer.weight.copy_(start.to(layer.weight.dtype))


def principal_frame(model, split, cfg, count: int = 256) -> None:
    """The product frame: the mean training covariance's leading eigenvectors (first ``count`` samples)."""
    datamodule = training_run.build_datamodule(cfg, cfg.data.objects[0], model, split)
    datamodule.setup("fit")
    train = datamodule._cached["train"]
    batch = default_collate([train[i] for i in range(min(count, len(train)))])
    model.eval()  # no BatchNorm statistics updated by this look at the data
    mean_covariance = model.head.pool(split.suffix(batch["features"])).mean(0)
    model.train()
    set_leading_frame(model, torch.linalg.eigh(mean_covariance).eigenvectors.flip(-1).double())


def dct_basis(height: int, width: int) -> torch.Tensor:
    """The orthonormal 2-D DCT-II basis of a row-major height x width grid, (N, N), lowest frequencies
    first: constant, the x and y ramps, the saddle, ..."""

    def cosines(n: int) -> torch.Tensor:  # (n positions, n frequencies)
        x, k = torch.arange(n, dtype=torch.float64)[:, None], torch.arange(n, dtype=torch.float64)[None]
        scale = torch.full_like(k, (2.0 / n) ** 0.5)
        scale[0, 0] = (1.0 / n) ** 0.5
        return scale * torch.cos(torch.pi * (x + 0.5) * k / n)

    ys, xs = cosines(height), cosines(width)
    pairs = sorted(
        ((ky, kx) for ky in range(height) for kx in range(width)), key=lambda p: (sum(p), abs(p[0] - p[1]))
    )
    return torch.stack([torch.outer(ys[:, ky], xs[:, kx]).flatten() for ky, kx in pairs], dim=1)


def dct_frame(model, split, cfg) -> None:
    """The product frame: the 4 smoothest spatial weightings of the feature grid (2-D DCT)."""
    set_leading_frame(model, dct_basis(*model.feature_shape[-2:]))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--variants", nargs="+", default=["full"])
    parser.add_argument("--head-init", default=None, help="a fixed seed of the BiMap frames, pca or dct")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    variants, names = VARIANTS, args.variants
    if args.head_init is not None:
        frames = {"pca": principal_frame, "dct": dct_frame}
        replace_head_frames(frames.get(args.head_init) or haar_frames(int(args.head_init)))
        variants = {f"{name}_head_init{args.head_init}": VARIANTS[name] for name in names}
        names = list(variants)
    STUDIES["seed_spread"] = Study(variants=variants, metric="add(-s)", paper_table="seed spread (issue 16)")
    base = load_config("demo", [*BASE, *args.overrides])
    run_study(base, "seed_spread", args.out, seeds=args.seeds, variants=names, progress=False)


if __name__ == "__main__":
    main()
