"""Cov2Pose inference latency split into backbone / covariance pooling / SPD head / decode (issue 5, sec. 6).

1. The paper config (tf_efficientnet_b6, 528 x 528 -> 17 x 17 x 2304, N = 289) and the demo config
   (efficientnet_lite0, 256 x 256 -> 8 x 8 x 1280, N = 64) at batch 1 and 8, with the SPD head in float32 and
   float64, and the same network with the first-order baseline head (global average pool + MLP): the ratio
   column is the network's total time over the baseline network's total time, measured in the same run.
2. Supplementary E's table: covariance pooling and SPD head time at H x W = 8^2, 17^2, 25^2 (C = 2304), next
   to the paper's A100 numbers; "head" runs the code as it is (ReEig's Cholesky shortcut skips the
   eigendecomposition when no eigenvalue needs lifting), "head, always eigh" forces one eigendecomposition per
   ReEig layer as a plain implementation would.
3. ``cov2pose predict``'s whole path per image (PNG decode, resize + normalisation, network, pose
   de-normalisation into results rows) for the demo's model (Lite0, 256 x 192 images) and the paper's B6
   (528 x 528 input from 640 x 480 images), at batch 1 and 8, through the eager checkpoint (the predict
   code itself) and through the ``cov2pose export`` program (.pt2) of the same checkpoint; the ratio is
   exported over eager, in the same run.

Random initialisation (timing only). Times are the best of N repetitions (the least disturbed on a shared
machine); ``--clock cpu`` uses process CPU time instead of wall time (it sums the threads).

Run: OMP_NUM_THREADS=2 python benchmarks/bench_latency.py [--quick] [--clock cpu]
     [--part split|resolution|predict]   (part 3 on a shared machine: --threads 1 --clock cpu)
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import timing
import torch

from cov2pose.models import build_head, create_backbone
from cov2pose.spd import reeig

PAPER_A100 = {8: (0.38, 7.8), 17: (0.50, 23.8), 25: (0.61, 68.6)}  # H: (CovPool ms, SPD head ms), suppl. E


CLOCK = time.perf_counter  # set from --clock in main()


def best_time(fn, repeats: int, warmup: int = 1) -> float:
    """Best of ``repeats`` timings after ``warmup`` calls."""
    return timing.best_time(fn, repeats, CLOCK, warmup)


def spdnet_always_eigh(head, x: torch.Tensor) -> torch.Tensor:
    """The head's SPDNet with an eigendecomposition in every ReEig (no Cholesky shortcut)."""
    for bimap, layer in zip(head.spdnet.bimap_layers, head.spdnet.reeig_layers, strict=True):
        x = reeig(bimap(x), layer.eps, use_shortcut=False)
    return x


def head_split(head, features: torch.Tensor, repeats: int) -> dict[str, float]:
    """Best seconds of head.pool, head.reduce, head.decode on ``features``."""
    pooled = head.pool(features)
    reduced = head.reduce(pooled)
    return {
        "pool": best_time(lambda: head.pool(features), repeats),
        "head": best_time(lambda: head.reduce(pooled), repeats),
        "decode": best_time(lambda: head.decode(reduced), repeats),
    }


@torch.no_grad()
def latency_table(quick: bool) -> None:
    configs = [
        ("demo", "efficientnet_lite0", 256),
        ("paper", "tf_efficientnet_b6", 528),
    ]
    print("1. Latency split (ms), random init, no_grad, channels_last backbone, 2 threads")
    header = ("config", "batch", "head", "backbone", "covpool", "SPD head", "decode", "total", "vs gap_mlp")
    print("  {:<6} {:>5} {:<18} {:>9} {:>8} {:>9} {:>7} {:>9} {:>10}".format(*header))
    for label, name, size in configs:
        torch.manual_seed(0)
        backbone = create_backbone(name).eval()
        for batch in (1, 8):
            heavy = label == "paper" and batch == 8
            repeats = 1 if (heavy and quick) else (2 if heavy else (3 if quick else 4))
            x = torch.randn(batch, 3, size, size)
            features = backbone(x)  # also the warm-up
            t_backbone = best_time(lambda: backbone(x), repeats, warmup=0)  # noqa: B023
            shape = tuple(features.shape[1:])
            rows = {}
            for head_name, dtype in (
                ("gap_mlp", torch.float32),
                ("spd", torch.float32),
                ("spd", torch.float64),
            ):
                head = build_head(head_name, shape, dtype=dtype).eval()
                parts = head_split(head, features, repeats=3 if quick else 10)
                rows[(head_name, dtype)] = parts
            base = t_backbone + sum(rows[("gap_mlp", torch.float32)].values())
            for (head_name, dtype), parts in rows.items():
                total = t_backbone + sum(parts.values())
                tag = head_name if head_name == "gap_mlp" else f"spd {str(dtype)[6:]}"
                if head_name == "spd" and dtype == torch.float32:
                    tag += f" N={shape[1] * shape[2]}"
                print(
                    f"  {label:<6} {batch:>5} {tag:<18} {1e3 * t_backbone:9.1f} {1e3 * parts['pool']:8.2f} "
                    f"{1e3 * parts['head']:9.2f} {1e3 * parts['decode']:7.2f} {1e3 * total:9.1f} "
                    f"{total / base:9.3f}x"
                )
    print("  (gap_mlp: 'covpool' = global average pool, 'SPD head' = its MLP; float64 = head_dtype float64)")


@torch.no_grad()
def supplementary_table(quick: bool) -> None:
    print("\n2. Supplementary E: CovPool and SPD head time (ms) on (B, 2304, H, W) features, auto SPD sizes")
    header = ("H x W", "batch", "dims", "covpool", "head", "head,always eigh", "head vs 17^2", "paper A100")
    print("  {:<6} {:>5} {:<22} {:>8} {:>8} {:>16} {:>12}  {}".format(*header))
    repeats = 3 if quick else 10
    for batch in (1, 8):
        results = {}
        for h in (8, 17, 25):
            torch.manual_seed(0)
            features = torch.rand(batch, 2304, h, h)
            head = build_head("spd", (2304, h, h)).eval()
            parts = head_split(head, features, repeats)
            pooled = head.pool(features)
            always = best_time(lambda: spdnet_always_eigh(head, pooled), repeats)  # noqa: B023
            results[h] = (head.dims, parts["pool"], parts["head"] + parts["decode"], always + parts["decode"])
        for h, (dims, pool, head_t, always) in results.items():
            paper = PAPER_A100[h]
            print(
                f"  {f'{h}^2':<6} {batch:>5} {str(dims):<22} {1e3 * pool:8.2f} {1e3 * head_t:8.2f} "
                f"{1e3 * always:16.2f} {head_t / results[17][2]:11.2f}x  {paper[0]:.2f} / {paper[1]:.1f}"
            )
    print("  ('head' includes the decode; paper: CovPool / SPD head per image on an A100 GPU)")


PREDICT_CONFIGS = (("demo", "demo", (192, 256)), ("paper", "lmo", (480, 640)))  # label, config, image (H, W)


def random_checkpoint(config_name: str, image_size: tuple[int, int], folder: Path) -> Path:
    """A checkpoint of the config's network with random weights (no download), as ``cov2pose train`` saves."""
    from cov2pose.engine.checkpoint import save_pose_model
    from cov2pose.engine.config import load_config
    from cov2pose.models import build_model

    cfg = load_config(config_name, ["model.pretrained=false", "model.weights=null"])
    torch.manual_seed(0)
    model = build_model(cfg.model.network()).eval()
    height, width = image_size
    meta = {
        "obj_id": 1,
        "dataset": "synthetic",
        "K": [[500.0, 0.0, width / 2], [0.0, 500.0, height / 2], [0.0, 0.0, 1.0]],
        "image_size": [height, width],
        "input_size": list(model.input_size),
        "config": cfg.to_dict(),
        "model_config": model.config.to_dict(),
        "normalizer": {"t_min": [-100.0, -100.0, 200.0], "t_range": [200.0, 200.0, 400.0]},
    }
    return save_pose_model(folder / f"{config_name}.safetensors", model, meta)


def write_images(folder: Path, image_size: tuple[int, int], count: int) -> list[Path]:
    """``count`` PNGs of smooth random colour fields with a little noise (they compress like renders)."""
    import numpy as np
    from PIL import Image

    rng = np.random.default_rng(0)
    height, width = image_size
    paths = []
    for index in range(count):
        blocks = rng.integers(0, 256, (height // 16 + 1, width // 16 + 1, 3), dtype=np.uint8)
        field = blocks.repeat(16, 0).repeat(16, 1)[:height, :width].astype(np.int16)
        noisy = np.clip(field + rng.integers(-4, 5, field.shape), 0, 255).astype(np.uint8)
        paths.append(folder / f"{index:06d}.png")
        Image.fromarray(noisy).save(paths[-1])
    return paths


def eager_path_times(predictor, paths: list[Path], repeats: int) -> dict[str, float]:
    """Seconds of ``cov2pose predict``'s chunk (``_predict_chunk``) on ``paths`` and of its steps."""
    from cov2pose.engine.inference.prediction import _predict_chunk, read_image_checked

    total = best_time(
        lambda: _predict_chunk(predictor, paths, list(range(len(paths))), None), repeats, warmup=1
    )
    decode = best_time(lambda: [read_image_checked(p, predictor.image_size) for p in paths], repeats)
    images = [read_image_checked(p, predictor.image_size) for p in paths]
    preprocess = best_time(lambda: torch.stack([predictor.to_input(im) for im in images]), repeats)
    x = torch.stack([predictor.to_input(im) for im in images])
    network = best_time(lambda: predictor.model(x), repeats)
    rest = max(total - decode - preprocess - network, 0.0)
    return {"decode": decode, "preprocess": preprocess, "network": network, "rest": rest, "total": total}


def exported_path_times(program, paths: list[Path], image_size, repeats: int) -> dict[str, float]:
    """Seconds of the same images through the exported program: decode, then the program (uint8 in)."""
    import numpy as np

    from cov2pose.engine.inference.prediction import read_image_checked

    def decode():
        return torch.from_numpy(np.stack([read_image_checked(p, image_size) for p in paths]))

    total = best_time(lambda: program(decode()), repeats, warmup=1)
    images = decode()
    network = best_time(lambda: program(images), repeats)
    return {"decode": max(total - network, 0.0), "network": network, "total": total}


@torch.no_grad()
def predict_path_table(quick: bool) -> None:
    from cov2pose.engine.inference.export import export_checkpoint
    from cov2pose.engine.inference.prediction import PosePredictor

    print("\n3. cov2pose predict's whole path, ms per image, random init: eager checkpoint vs exported .pt2")
    header = ("config", "batch", "path", "decode", "resize+norm", "network", "rest", "total", "vs eager")
    print("  {:<6} {:>5} {:<8} {:>8} {:>11} {:>9} {:>7} {:>9} {:>9}".format(*header))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for label, config_name, image_size in PREDICT_CONFIGS:
            checkpoint = random_checkpoint(config_name, image_size, folder)
            tic = time.perf_counter()
            export_checkpoint(checkpoint, folder / f"{config_name}.pt2")
            print(f"  ({label}: export took {time.perf_counter() - tic:.0f} s)")
            program = torch.export.load(folder / f"{config_name}.pt2").module()
            predictor = PosePredictor(checkpoint)
            (folder / config_name).mkdir()
            paths = write_images(folder / config_name, image_size, 8)
            for batch in (1, 8):
                heavy = label == "paper" and batch == 8
                repeats = 1 if heavy else (2 if quick else 3)
                eager = eager_path_times(predictor, paths[:batch], repeats)
                exported = exported_path_times(program, paths[:batch], image_size, repeats)
                for name, row in (("eager", eager), ("exported", exported)):
                    ms = {key: f"{1e3 * value / batch:.1f}" for key, value in row.items()}
                    steps = (ms["decode"], ms.get("preprocess", "-"), ms["network"], ms.get("rest", "-"))
                    print(
                        f"  {label:<6} {batch:>5} {name:<8} {steps[0]:>8} {steps[1]:>11} {steps[2]:>9} "
                        f"{steps[3]:>7} {ms['total']:>9} {row['total'] / eager['total']:8.2f}x"
                    )
    print("  (eager: the predict code itself; 'rest' = de-normalisation and results rows; exported: the")
    print("   program takes the decoded uint8 images and does resize, normalisation and pose decode itself)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parts = ("all", "split", "resolution", "predict")
    parser.add_argument("--part", choices=parts, default="all", help="1, 2, 3 or all")
    timing.add_clock_arguments(parser)
    args = parser.parse_args()
    global CLOCK
    CLOCK = timing.clock_from(args)
    print(f"clock: {args.clock}, {args.threads} threads, best of N repetitions")
    t0 = time.perf_counter()
    if args.part in ("all", "split"):
        latency_table(args.quick)
    if args.part in ("all", "resolution"):
        supplementary_table(args.quick)
    if args.part in ("all", "predict"):
        predict_path_table(args.quick)
    print(f"\n(total benchmark time {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
