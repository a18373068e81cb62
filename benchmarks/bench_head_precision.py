"""SPD head precision on real ImageNet features: float32 against float64 (issue 5, section 6).

Features: ImageNet-pretrained EfficientNet-Lite0 (the PyPI weights) at 544 x 544 -> (B, 1280, 17, 17), the
paper's N = 289. Images: 8 crops / flips of matplotlib's bundled Grace Hopper photo (a real photo; the only
one installed here), and, for contrast, 8 uniform-noise images (a weak proxy: noise gives far better
conditioned covariances than real photos).

Prints: the covariance spectrum (condition number, eigenvalues below 1e-4 and below float32 resolution),
per ReEig layer the fraction of eigenvalues lifted, float32 vs float64 agreement of the head's outputs and
gradients (w.r.t. the features and each BiMap weight), the forward+backward time of both, the same with
``cov_normalize="trace"``, and a recommendation for the default ``head_dtype``.

Run: OMP_NUM_THREADS=2 python benchmarks/bench_head_precision.py   (about 1 minute on 2 CPU cores)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from cov2pose.models import build_head, create_backbone
from cov2pose.pose import pose_loss, random_rotation
from cov2pose.spd import spatial_covariance

PHOTO = Path(__import__("matplotlib").get_data_path()) / "sample_data" / "grace_hopper.jpg"


def photo_batch(size: int, n: int, seed: int = 0) -> torch.Tensor:
    """n random crops (60-100 % of the side) of the bundled photo, every other one mirrored, in [0, 1]."""
    from PIL import Image

    img = Image.open(PHOTO).convert("RGB")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        s = rng.uniform(0.6, 1.0)
        cw, ch = int(img.width * s), int(img.height * s)
        x0, y0 = rng.integers(0, img.width - cw + 1), rng.integers(0, img.height - ch + 1)
        crop = img.crop((x0, y0, x0 + cw, y0 + ch)).resize((size, size), Image.BICUBIC)
        if i % 2:
            crop = crop.transpose(Image.FLIP_LEFT_RIGHT)
        out.append(torch.from_numpy(np.asarray(crop).copy()).permute(2, 0, 1).float() / 255)
    return torch.stack(out)


def spectrum_report(features: torch.Tensor, label: str) -> None:
    cov = spatial_covariance(features.double())
    ev = torch.linalg.eigvalsh(cov)
    lam_max = ev[:, -1]
    cond = lam_max / ev[:, 0].clamp_min(1e-300)
    below = (ev < 1e-4).double().mean(-1)
    unresolved = (ev < torch.finfo(torch.float32).eps * lam_max[:, None]).double().mean(-1)
    trace_mean = ev.mean(-1)
    print(
        f"  {label:<7} cond median {cond.median():.2e} max {cond.max():.2e} | eig < 1e-4: "
        f"mean {100 * below.mean():.1f}% max {100 * below.max():.1f}% | below float32 resolution "
        f"(eps32 * lambda_max): mean {100 * unresolved.mean():.1f}% | mean eigenvalue {trace_mean.mean():.3f}"
    )


def _eq10(out: dict, R_gt, t_gt) -> torch.Tensor:
    """The paper's training loss on a head's output (targets already normalised)."""
    return pose_loss(out["R"], out["t"], out["u"], out["v"], R_gt, t_gt)["loss"]


def head_pass(head, features: torch.Tensor, R_gt, t_gt):
    """One forward + backward of the head; returns outputs, gradients and lifted fractions."""
    head.zero_grad(set_to_none=True)
    features = features.detach().clone().requires_grad_(True)
    out = head(features)
    loss = _eq10(out, R_gt, t_gt)
    loss.backward()
    return {
        "R": out["R"].detach().double(),
        "t": out["t"].detach().double(),
        "g_features": features.grad.double(),
        "g_weights": [b.weight.grad.double() for b in head.spdnet.bimap_layers],
        "lifted": [layer.last_lifted_fraction for layer in head.reeig_layers],
    }


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm().clamp_min(1e-300))


def copy_weights(dst, src) -> None:
    with torch.no_grad():
        for d, s in zip(dst.spdnet.bimap_layers, src.spdnet.bimap_layers, strict=True):
            d.weight.copy_(s.weight.to(d.weight.dtype))


def align_first_bimap_with_low_variance(head, features: torch.Tensor) -> None:
    """Worst case: the first BiMap looks at the lowest-variance directions of the (batch-mean) covariance."""
    cov = spatial_covariance(features.double()).mean(0)
    _, vecs = torch.linalg.eigh(cov)
    n_out = head.spdnet.bimap_layers[0].n_out
    with torch.no_grad():
        head.spdnet.bimap_layers[0].weight.copy_(vecs[:, :n_out].to(head.dtype))


def timed_pair(fn_a, fn_b, repeats: int) -> tuple[float, float]:
    """Median times of two functions, run alternately so that load drift on a shared machine hits both."""
    fn_a(), fn_b()  # warm-up
    times_a, times_b = [], []
    for _ in range(repeats):
        for fn, times in ((fn_a, times_a), (fn_b, times_b)):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    return float(np.median(times_a)), float(np.median(times_b))


def compare(features, R_gt, t_gt, scenario: str, cov_normalize, repeats: int, seed: int = 0) -> dict:
    shape = tuple(features.shape[1:])
    torch.manual_seed(seed)
    h64 = build_head("spd", shape, dtype=torch.float64, cov_normalize=cov_normalize)
    if scenario == "low-variance W1":
        align_first_bimap_with_low_variance(h64, features)
    h32 = build_head("spd", shape, dtype=torch.float32, cov_normalize=cov_normalize)
    copy_weights(h32, h64)
    r64 = head_pass(h64, features, R_gt, t_gt)
    r32 = head_pass(h32, features, R_gt, t_gt)
    row = {
        "scenario": scenario,
        "norm": cov_normalize or "none",
        "dims": h64.dims,
        "lifted": r64["lifted"],
        "R": rel(r32["R"], r64["R"]),
        "t": rel(r32["t"], r64["t"]),
        "g_feat": rel(r32["g_features"], r64["g_features"]),
        "g_w": [rel(a, b) for a, b in zip(r32["g_weights"], r64["g_weights"], strict=True)],
        "cos_feat": float(
            torch.nn.functional.cosine_similarity(
                r32["g_features"].flatten(), r64["g_features"].flatten(), dim=0
            )
        ),
    }
    if repeats:
        row["t32"], row["t64"] = timed_pair(
            lambda: head_pass(h32, features, R_gt, t_gt),
            lambda: head_pass(h64, features, R_gt, t_gt),
            repeats,
        )
    return row


def train_losses(head, features, R_gt, t_gt, steps: int, stiefel_lr: float) -> tuple[np.ndarray, list[float]]:
    from cov2pose.spd import MixedOptimizer

    opt = MixedOptimizer(head.parameters(), stiefel_lr=stiefel_lr)
    losses, lifted_max = [], [0.0] * len(head.reeig_layers)
    for _ in range(steps):
        opt.zero_grad(set_to_none=True)
        loss = _eq10(head(features), R_gt, t_gt)
        loss.backward()
        opt.step()
        losses.append(loss.item())
        lifted_max = [
            max(a, layer.last_lifted_fraction) for a, layer in zip(lifted_max, head.reeig_layers, strict=True)
        ]
    return np.array(losses), lifted_max


def train_drift(features, steps: int, stiefel_lr: float, seed: int) -> dict:
    """Head-only training from one init: float64, float32, and float64 on features perturbed by 1e-7
    (relative; float32's resolution) as the control for how chaotic the trajectory is by itself.

    Returns, for float32 and for the control, the first step whose loss differs from the float64 run by
    more than 1 % (``steps`` if never) and the loss ratios at the end.
    """
    g = torch.Generator().manual_seed(seed)
    R_gt = random_rotation(features.shape[0], generator=g)
    t_gt = torch.rand(features.shape[0], 3, generator=g)
    noise = torch.randn(features.shape, generator=g, dtype=torch.float64)
    shape = tuple(features.shape[1:])
    torch.manual_seed(seed)
    reference = build_head("spd", shape, dtype=torch.float64)
    runs = {}
    for label, dtype, feats in (
        ("float64", torch.float64, features),
        ("float32", torch.float32, features),
        ("control", torch.float64, features.double() * (1 + 1e-7 * noise)),
    ):
        head = build_head("spd", shape, dtype=dtype)
        copy_weights(head, reference)
        runs[label] = train_losses(head, feats, R_gt, t_gt, steps, stiefel_lr)
    base = runs["float64"][0]
    out = {"lifted": runs["float64"][1], "final64": base[-1]}
    for label in ("float32", "control"):
        diff = np.abs(runs[label][0] - base) / np.abs(base)
        out[label] = int(np.argmax(diff > 1e-2)) if (diff > 1e-2).any() else steps
        out[label + "_final"] = runs[label][0][-1]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--size", type=int, default=544)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--train-steps", type=int, default=40)
    parser.add_argument("--stiefel-lr", type=float, default=1e-2)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    backbone = create_backbone("efficientnet_lite0", pretrained="imagenet-lite0").eval()
    mean = torch.tensor(backbone.mean)[:, None, None]
    std = torch.tensor(backbone.std)[:, None, None]
    images = {
        "photo": photo_batch(args.size, args.batch),
        "noise": torch.rand(args.batch, 3, args.size, args.size, generator=torch.Generator().manual_seed(0)),
    }
    feats = {}
    with torch.no_grad():
        for name, x in images.items():
            feats[name] = backbone((x - mean) / std)
    print(
        f"EfficientNet-Lite0 (ImageNet) at {args.size} px, batch {args.batch}: features "
        f"{tuple(feats['photo'].shape)} -> spatial covariance {feats['photo'].shape[-1] ** 2} x "
        f"{feats['photo'].shape[-1] ** 2}\n"
    )
    print("Covariance spectrum (float64):")
    for name, f in feats.items():
        spectrum_report(f, name)

    g = torch.Generator().manual_seed(1)
    R_gt = random_rotation(args.batch, generator=g)
    t_gt = torch.rand(args.batch, 3, generator=g)

    rows = []
    for data in ("photo", "noise"):
        for scenario in ("random init", "low-variance W1"):
            for norm in (None, "trace"):
                timed_row = data == "photo" and norm is None and scenario == "random init"
                timing = args.repeats if timed_row else 0
                row = compare(feats[data], R_gt, t_gt, scenario, norm, timing)
                row["data"] = data
                rows.append(row)

    print("\nReEig: fraction of eigenvalues lifted per layer (float64 head), dims", rows[0]["dims"])
    for r in rows:
        lifted = " ".join(f"{100 * f:5.1f}%" for f in r["lifted"])
        print(f"  {r['data']:<6} {r['scenario']:<16} cov_normalize={r['norm']:<6} {lifted}")

    print("\nfloat32 head vs float64 head (same weights): relative errors ||x32 - x64|| / ||x64||")
    header = ("data", "scenario", "norm", "R", "t", "dL/dfeat", "cos")
    print("  {:<6} {:<16} {:<6} {:>9} {:>9} {:>9} {:>9}  dL/dW per BiMap".format(*header))
    for r in rows:
        gw = " ".join(f"{e:.1e}" for e in r["g_w"])
        values = (r["data"], r["scenario"], r["norm"], r["R"], r["t"], r["g_feat"], r["cos_feat"])
        print("  {:<6} {:<16} {:<6} {:9.1e} {:9.1e} {:9.1e} {:9.6f}  ".format(*values) + gw)

    timing = rows[0]
    ratio = timing["t64"] / timing["t32"]
    step = backbone_step_time(backbone, images["photo"], repeats=2)
    overhead = (timing["t64"] - timing["t32"]) / (step + timing["t32"])
    print(f"\nHead forward+backward, batch {args.batch}, N = 289 (covariance + SPDNet + decode + loss):")
    print(
        f"  float32 {1e3 * timing['t32']:.1f} ms (baseline 1.00x)   float64 {1e3 * timing['t64']:.1f} ms "
        f"({ratio:.2f}x)"
    )
    print(
        f"  backbone forward+backward (Lite0, {args.size} px) {1e3 * step:.0f} ms: float64 adds "
        f"{100 * overhead:.1f}% to a whole training step"
    )

    print(
        f"\nHead-only training on the photo features, {args.train_steps} MixedOptimizer steps "
        f"(stiefel_lr {args.stiefel_lr:g}, random pose targets), same init per seed."
    )
    print(
        "  'first 1% step' = first step whose loss differs from the float64 run by more than 1%; "
        "control = float64 on features perturbed by 1e-7 (relative)"
    )
    drifts = []
    for seed in range(args.seeds):
        d = train_drift(feats["photo"], args.train_steps, args.stiefel_lr, seed)
        drifts.append(d)
        lifted = " ".join(f"{100 * f:.1f}%" for f in d["lifted"])
        print(
            f"  seed {seed}: first 1% step float32 {d['float32']:3d}, control {d['control']:3d} | final "
            f"loss float64 {d['final64']:.3f} float32 {d['float32_final']:.3f} control "
            f"{d['control_final']:.3f} | max lifted per ReEig {lifted}"
        )

    worst = max(max(r["g_feat"], *r["g_w"]) for r in rows if r["data"] == "photo")
    f32_first = float(np.mean([d["float32"] for d in drifts]))
    control_first = float(np.mean([d["control"] for d in drifts]))
    print("\nRecommendation:")
    if worst > 1e-3 or f32_first < 0.5 * control_first:
        print(
            f"  head_dtype = float64: float32 gradients differ by up to {worst:.1e} (relative) on photo "
            f"features, or float32 training departs early (step {f32_first:.0f} vs {control_first:.0f}); "
            f"float64 costs {ratio:.2f}x the head, {100 * overhead:.1f}% of a step."
        )
    else:
        print(
            f"  head_dtype = float32: gradients agree with float64 to {worst:.1e} (relative, worst case) on "
            f"photo features, and float32 training departs from float64 no sooner than float64 does from "
            f"1e-7 input noise (mean first-1% step {f32_first:.0f} vs {control_first:.0f}); float64 costs "
            f"{ratio:.2f}x the head time ({100 * overhead:+.1f}% of a Lite0 step here)."
        )


def backbone_step_time(backbone, images: torch.Tensor, repeats: int) -> float:
    """Median forward+backward time of the backbone alone on ``images`` (train mode)."""
    backbone.train()
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        backbone(images).square().mean().backward()
        times.append(time.perf_counter() - t0)
    backbone.zero_grad(set_to_none=True)
    backbone.eval()
    return float(np.median(times[1:]))


if __name__ == "__main__":
    main()
