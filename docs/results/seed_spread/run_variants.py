"""Seed-spread study of issue 16 section 2: the full model (SPD head) at the paper study's demo budget,
with candidate fixes as extra variants, through the product's ablation runner (one shared rendered
dataset and feature cache in OUT; resumable: finished runs are read back).

    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=src python docs/results/seed_spread/run_variants.py \
        --out /tmp/ss/study --seeds 0 1 2 --variants full

The base is the paper study's: ``--config demo synth.n_train=2000 trainer.max_epochs=3``.
"""

from __future__ import annotations

import argparse

from cov2pose.engine.ablation import STUDIES, Study, run_study
from cov2pose.engine.config import load_config

VARIANTS = {
    "full": (),
    "full_trace": ("model.cov_normalize=trace",),
    "full_float32": ("model.head_dtype=float32",),
    "full_stiefel_lr1e-1": ("optim.stiefel_lr=1e-1",),
    "full_stiefel_lr3e-2": ("optim.stiefel_lr=3e-2",),
    "full_warmup10": ("optim.warmup_fraction=0.1",),
    "B_channel_covariance": STUDIES["paper"].variants["B_channel_covariance"],
}
BASE = ["synth.n_train=2000", "trainer.max_epochs=3", "trainer.progress_bar=false"]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--variants", nargs="+", default=["full"])
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    STUDIES["seed_spread"] = Study(variants=VARIANTS, metric="add(-s)", paper_table="seed spread (issue 16)")
    base = load_config("demo", [*BASE, *args.overrides])
    run_study(base, "seed_spread", args.out, seeds=args.seeds, variants=args.variants, progress=False)


if __name__ == "__main__":
    main()
