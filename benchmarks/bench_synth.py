"""Images written per second by ``cov2pose synth`` for the default scene, on one process.

CPU-seconds count every thread of the process (llvmpipe rasterises on threads), so "images per
CPU-second" is the rate one dedicated core would give, and does not drop when other processes share the
machine. Prints three rates measured in this run: the renderer alone (one RGB + depth + id pass of the default
scene's targets), a full synthetic image without writing (layout, silhouettes, render, background,
noise), and the whole generator writing BOP files (PNG rgb / depth / masks, json); plus their ratios.

    OMP_NUM_THREADS=1 python benchmarks/bench_synth.py [--images 100] [--width 640 --height 480]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=100)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--jpg", action="store_true", help="write rgb as JPEG")
    args = parser.parse_args()

    from cov2pose.data.synthetic import SynthSpec
    from cov2pose.data.synthetic.generator import SceneRenderer, generate_dataset, resolve_objects
    from cov2pose.data.synthetic.layout import place_targets
    from cov2pose.render import Instance

    w, h, n = args.width, args.height, args.images
    fmt = "jpg" if args.jpg else "png"
    spec = SynthSpec(n_train=n, n_test=0, width=w, height=h, rgb_format=fmt)
    K = spec.K
    models = resolve_objects(None)
    state = SceneRenderer(models, spec)
    rng = np.random.default_rng(0)
    layouts = [place_targets(rng, state.centers, state.radii, K, w, h, state.config) for _ in range(n)]
    state.render_image(rng)  # warm-up: shader compilation, first texture use

    def rates(fn) -> tuple[float, float]:
        """(images per wall second, images per CPU second of this process, all its threads)."""
        wall, cpu = time.perf_counter(), time.process_time()
        fn()
        return n / (time.perf_counter() - wall), n / (time.process_time() - cpu)

    def render_only():
        for placements in layouts:
            state.renderer.render([Instance(f"target{p.index}", p.R, p.t) for p in placements], K)

    def full_images():
        for _ in range(n):
            state.render_image(rng)

    render_rate, render_cpu = rates(render_only)
    image_rate, image_cpu = rates(full_images)
    state.close()

    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "synth")
        # includes the renderer start-up and writing models/
        write_rate, write_cpu = rates(lambda: generate_dataset(out, spec, progress=False))

    print(
        f"default scene: objects {', '.join(m.name for m in models)}, {w}x{h}, {n} images, "
        f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'unset')}, rgb {'jpg' if args.jpg else 'png'}"
    )
    print("                                   images/s (wall)   images per CPU-second")
    print(f"render pass only (rgb+depth+id):   {render_rate:10.1f} {render_cpu:18.1f}")
    print(f"full image, not written:           {image_rate:10.1f} {image_cpu:18.1f}")
    print(f"generate_dataset, written as BOP:  {write_rate:10.1f} {write_cpu:18.1f}   (goal >= 20)")
    print(
        f"ratios: written / render pass = {write_rate / render_rate:.2f}, "
        f"written / full image = {write_rate / image_rate:.2f}"
    )


if __name__ == "__main__":
    main()
