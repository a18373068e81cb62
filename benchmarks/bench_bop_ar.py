"""Cost of evaluate's BOP AR (VSD, MSSD, MSPD) per test instance, against ADD(-S) on the same poses.

Renders (or reuses, with --data) a small dataset of the benchmark's objects and views (duck, cup with its
continuous symmetry, bunny; 320 x 240, two occluders, depth), perturbs the true poses like a network's
estimates (about 10 degrees, 10 mm), times ``object_recall_counts`` per object (all three errors, then
MSSD + MSPD alone) and the ADD / ADI errors of the same poses, and extrapolates to the benchmark's 900
instances. Run: ``python benchmarks/bench_bop_ar.py --images 30``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation
from timing import add_clock_arguments, clock_from

from cov2pose.data.bop import BOPObjectDataset, load_model_points
from cov2pose.engine.config import load_config
from cov2pose.engine.inference.bop_ar import object_recall_counts
from cov2pose.metrics import add_batch, adi_batch


def _dataset(root: Path, images: int) -> Path:
    from cov2pose.data.synthetic import generate_dataset

    synth = load_config("benchmark", []).to_dict()["synth"]
    synth.update(n_train=0, n_test=images, preview=False, rgb_format="png", workers=1)
    synth.pop("workers")
    generate_dataset(root, progress=False, **synth)
    return root


def _estimates(R, t, seed: int):
    rng = np.random.default_rng(seed)
    noise = Rotation.from_rotvec(rng.normal(size=(len(R), 3)) * np.radians(10.0) / np.sqrt(3)).as_matrix()
    return R @ noise, t + rng.normal(size=t.shape) * 10.0 / np.sqrt(3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=30, help="test images to render (each holds 3 objects)")
    parser.add_argument("--data", type=Path, help="an existing BOP dataset with depth instead of rendering")
    add_clock_arguments(parser, threads=1)
    args = parser.parse_args()
    clock = clock_from(args)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.data or _dataset(Path(tmp) / "data", args.images)
        totals = {"ar": 0.0, "mssd+mspd": 0.0, "add": 0.0}
        count = 0
        for obj_id in (1, 2, 3):
            dataset = BOPObjectDataset(root, "test", obj_id, min_visib_fract=0.0)
            R_gt, t_gt = dataset.poses()
            keys = [(s, i) for s, i, _ in dataset.keys()]
            R, t = _estimates(R_gt, t_gt, obj_id)
            scores = np.ones(len(R))
            for name, with_vsd in (("ar", True), ("mssd+mspd", False)):
                start = clock()
                counts, _ = object_recall_counts(root, "test", obj_id, keys, R, t, scores, with_vsd=with_vsd)
                totals[name] += clock() - start
            points = load_model_points(root, obj_id)
            start = clock()
            add_batch(R, t, R_gt, t_gt, points), adi_batch(R, t, R_gt, t_gt, points)
            totals["add"] += clock() - start
            count += len(R)
            print(f"obj {obj_id}: {len(R)} instances, {len(points)} model points, scores {counts.scores()}")
    for name, seconds in totals.items():
        per = seconds / count
        print(
            f"{name:10s} {1000 * per:8.2f} ms / instance  x{per / (totals['add'] / count):7.1f} ADD(-S)"
            f"  -> {900 * per:6.1f} s for 900 instances"
        )


if __name__ == "__main__":
    main()
