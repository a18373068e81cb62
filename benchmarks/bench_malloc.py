"""glibc malloc tuning (cov2pose._malloc): speed and page faults with and without it, in one run.

    python benchmarks/bench_malloc.py [--steps 4]

Each setting runs in its own process (mallopt acts process-wide, before torch allocates), on the demo config
(EfficientNet-Lite0 at 256 x 192, batch 32): the frozen prefix's forward as feature caching runs it, one
training step of the trainable part on cached features, and the inference forward at batch 1 and 8. Printed:
ms per image, minor page faults per image and the ratio default / tuned (> 1: the tuning is faster).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

PROBE = r"""
import json, resource, sys, time
from cov2pose._malloc import tune_glibc_malloc
applied = tune_glibc_malloc()
import torch
sys.path.insert(0, sys.argv[2])
from bench_train_throughput import _module
from cov2pose.engine.config import load_config

steps = int(sys.argv[1])
cfg = load_config("demo")
module, model, split, optimizer = _module(cfg)
module.log = lambda *a, **k: None
h, w = cfg.model.input_size

def timed(fn, images):
    fn()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    tic = time.perf_counter()
    for _ in range(steps):
        fn()
    seconds = time.perf_counter() - tic
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    return {"ms_per_image": 1000 * seconds / (steps * images), "faults_per_image": faults / (steps * images)}

images = torch.randn(32, 3, h, w)
poses = {"R": torch.eye(3).expand(32, 3, 3).clone(), "t": torch.tensor([[0.0, 0.0, 500.0]] * 32)}
split.freeze_prefix()
with torch.no_grad():
    batch = {"features": split.prefix(images), **poses}

def cache():
    with torch.no_grad():
        split.prefix(images)

def train():
    optimizer.zero_grad(set_to_none=True)
    module.training_step(batch, 0).backward()
    optimizer.step()

def infer(n):
    def run():
        with torch.no_grad():
            model(images[:n])
    return run

model.train()
rows = {"feature caching (prefix, batch 32)": timed(cache, 32)}
rows["training step (cached, batch 32)"] = timed(train, 32)
model.eval()
rows["inference (batch 1)"] = timed(infer(1), 1)
rows["inference (batch 8)"] = timed(infer(8), 8)
print(json.dumps({"applied": applied, "rows": rows}))
"""


def run(tuned: bool, steps: int) -> dict:
    env = {**os.environ, "COV2POSE_MALLOC_TUNING": "1" if tuned else "0"}
    here = os.path.dirname(os.path.abspath(__file__))
    out = subprocess.run(
        [sys.executable, "-c", PROBE, str(steps), here], capture_output=True, text=True, env=env, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4)
    args = parser.parse_args()
    default, tuned = run(False, args.steps), run(True, args.steps)
    print(f"tuning applied: {tuned['applied']} (glibc only)")
    print(f"{'stage':38s} {'default ms/img':>14s} {'tuned ms/img':>12s} {'ratio':>6s} {'faults/img':>18s}")
    for name, d in default["rows"].items():
        t = tuned["rows"][name]
        print(
            f"{name:38s} {d['ms_per_image']:14.2f} {t['ms_per_image']:12.2f} "
            f"{d['ms_per_image'] / t['ms_per_image']:6.2f} "
            f"{d['faults_per_image']:8.0f} -> {t['faults_per_image']:<8.0f}"
        )


if __name__ == "__main__":
    main()
