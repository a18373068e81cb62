"""The paper's Figure 1 study: does a representation's distance follow the pose distance?

Pairs of images are sorted by the SE(3) distance between their ground-truth poses and binned; per bin we
average (i) the Log-Euclidean distance between the spatial covariances of the images' backbone features and
(ii) the cosine and Euclidean distances between the flattened features. The paper (Figure 1, supplementary
H) finds the covariance distance growing with the pose distance and the flattened-feature distances nearly
flat, with an ImageNet-pretrained EfficientNet-B6 and no pose training.

    python -m cov2pose.analysis.figure1 --data DATA/lm --split train --obj-id 1 --out fig1/

writes ``fig1/figure1.png`` and ``fig1/figure1.json``. The functional core (``se3_distance``,
``pairwise_log_euclidean``, ``bin_by_pose_distance``...) works on tensors and is usable on its own.

SE(3) distance: the product metric sqrt(theta^2 + (|t1 - t2| / translation_scale)^2), theta the SO(3)
geodesic angle in radians; ``translation_scale`` (default: the median pairwise translation distance of the
set, so both parts weigh alike) converts millimetres into radian-comparable units.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from cov2pose._files import write_text_atomic
from cov2pose.pose import geodesic_distance
from cov2pose.spd import logeig, spatial_covariance


def se3_distance(R1: Tensor, t1: Tensor, R2: Tensor, t2: Tensor, translation_scale: float = 1.0) -> Tensor:
    """sqrt(angle(R1^T R2)^2 + (|t1 - t2| / translation_scale)^2): (..., 3, 3), (..., 3) x2 -> (...)."""
    if translation_scale <= 0:
        raise ValueError(f"translation_scale must be positive, got {translation_scale!r}")
    angle = geodesic_distance(R1, R2)
    shift = torch.linalg.vector_norm(t1 - t2, dim=-1) / translation_scale
    return torch.sqrt(angle**2 + shift**2)


def regularized_log(cov: Tensor, relative_eps: float = 1e-4) -> Tensor:
    """logm(C + eps I) with eps = relative_eps * tr(C) / N, in float64: (..., N, N) -> (..., N, N).

    Spatial covariances of CNN features are nearly singular (condition ~1e7, some eigenvalues at rounding
    level), so the logarithm needs a floor; one relative to the mean eigenvalue keeps the distance
    invariant to the features' overall scale.
    """
    cov = cov.double()
    n = cov.shape[-1]
    eps = relative_eps * torch.diagonal(cov, dim1=-2, dim2=-1).sum(-1) / n
    eye = torch.eye(n, dtype=cov.dtype, device=cov.device)
    return logeig(cov + eps[..., None, None] * eye)


def pairwise_log_euclidean(logs: Tensor) -> Tensor:
    """||log A_i - log A_j||_F for all pairs: (M, N, N) matrix logarithms -> (M, M)."""
    return torch.cdist(logs.flatten(1)[None], logs.flatten(1)[None])[0]


def pairwise_cosine(features: Tensor) -> Tensor:
    """1 - cos(f_i, f_j) between flattened features: (M, ...) -> (M, M)."""
    flat = torch.nn.functional.normalize(features.flatten(1).double(), dim=1)
    return (1 - flat @ flat.T).clamp_min(0)


def pairwise_euclidean(features: Tensor) -> Tensor:
    """|f_i - f_j| between flattened features: (M, ...) -> (M, M)."""
    flat = features.flatten(1).double()
    return torch.cdist(flat[None], flat[None])[0]


def pairwise_se3(R: Tensor, t: Tensor, translation_scale: float | None = None) -> tuple[Tensor, float]:
    """All-pairs SE(3) distances (M, M) and the translation scale used (median pair distance if None)."""
    R, t = R.double(), t.double()
    shifts = torch.cdist(t[None], t[None])[0]
    if translation_scale is None:
        upper = shifts[torch.triu_indices(len(t), len(t), 1).unbind()]
        translation_scale = float(upper.median()) if upper.numel() and float(upper.median()) > 0 else 1.0
    return se3_distance(R[:, None], t[:, None], R[None, :], t[None, :], translation_scale), translation_scale


def bin_by_pose_distance(
    pose_distance: Tensor, representation_distances: dict[str, Tensor], n_bins: int = 10
) -> dict[str, Any]:
    """Average each representation distance over pairs binned by pose distance (equal-width bins).

    Args:
        pose_distance: (M, M) pose distances; only pairs i < j are used.
        representation_distances: name -> (M, M) distances between the same images.
        n_bins: number of bins between the smallest and largest pair distance.

    Returns:
        dict: "edges" (n_bins + 1), "centers", "counts", and per name a list of bin means (None for an empty
        bin) and its Spearman rank correlation with the pose distance over all pairs ("<name>_spearman").
    """
    m = pose_distance.shape[0]
    if m < 3:
        raise ValueError(f"need at least 3 images for the pose-distance study, got {m}")
    i, j = torch.triu_indices(m, m, 1)
    x = pose_distance[i, j].double()
    edges = torch.linspace(float(x.min()), float(x.max()), n_bins + 1, dtype=torch.float64)
    which = torch.bucketize(x, edges[1:-1], right=True)
    result: dict[str, Any] = {
        "edges": edges.tolist(),
        "centers": ((edges[1:] + edges[:-1]) / 2).tolist(),
        "counts": torch.bincount(which, minlength=n_bins).tolist(),
    }
    for name, dist in representation_distances.items():
        y = dist[i, j].double()
        means = [float(y[which == b].mean()) if bool((which == b).any()) else None for b in range(n_bins)]
        result[name] = means
        result[name + "_spearman"] = spearman(x, y)
    return result


def spearman(x: Tensor, y: Tensor) -> float:
    """Spearman rank correlation of two 1-D tensors (ties get average ranks); NaN if one is constant."""
    from scipy.stats import spearmanr

    a, b = x.cpu().numpy(), y.cpu().numpy()
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


def bootstrap_spearman(
    pose_distance: Tensor,
    representation_distances: dict[str, Tensor],
    n_resamples: int = 200,
    seed: int = 0,
    differences: Sequence[tuple[str, str]] = (),
) -> dict[str, list[float]]:
    """95% percentile intervals of each representation distance's Spearman correlation with the pose
    distance. Images, not pairs, are resampled (the pairs of one image are not independent); each resample
    keeps its distinct images, so no pair compares an image with itself. Each (a, b) of ``differences``
    adds "a_minus_b": the interval of a's correlation minus b's on the same resamples (paired, so it is
    narrower than the two intervals' overlap suggests)."""
    rng = np.random.default_rng(seed)
    m = pose_distance.shape[0]
    draws: dict[str, list[float]] = {name: [] for name in representation_distances}
    for _ in range(n_resamples):
        picked = torch.as_tensor(np.unique(rng.integers(0, m, m)))
        i, j = torch.triu_indices(len(picked), len(picked), 1)
        a, b = picked[i], picked[j]
        x = pose_distance[a, b].double()
        for name, dist in representation_distances.items():
            draws[name].append(spearman(x, dist[a, b].double()))
    samples = {name: np.asarray(v) for name, v in draws.items()}
    for first, second in differences:
        samples[f"{first}_minus_{second}"] = samples[first] - samples[second]
    return {
        name: [float(np.nanpercentile(v, 2.5)), float(np.nanpercentile(v, 97.5))]
        for name, v in samples.items()
    }


def pose_representation_alignment(
    features: Tensor,
    R: Tensor,
    t: Tensor,
    n_bins: int = 10,
    translation_scale: float | None = None,
    n_bootstrap: int = 0,
) -> dict:
    """The whole study on backbone features (M, C, h, w) of M images with poses R (M, 3, 3), t (M, 3);
    ``n_bootstrap`` > 0 adds "<name>_spearman_ci" (95% intervals, :func:`bootstrap_spearman`), also for
    the paired differences "log_euclidean_minus_<other>"."""
    if features.ndim != 4 or features.shape[0] != R.shape[0] or R.shape[0] != t.shape[0]:
        raise ValueError(
            f"expected features (M, C, h, w), R (M, 3, 3), t (M, 3) for the same M, got "
            f"{tuple(features.shape)}, {tuple(R.shape)}, {tuple(t.shape)}"
        )
    logs = regularized_log(spatial_covariance(features.double()))
    pose, scale = pairwise_se3(R, t, translation_scale)
    distances = {
        "log_euclidean": pairwise_log_euclidean(logs),
        "cosine": pairwise_cosine(features),
        "euclidean": pairwise_euclidean(features),
    }
    result = bin_by_pose_distance(pose, distances, n_bins=n_bins)
    if n_bootstrap:
        pairs = [("log_euclidean", other) for other in distances if other != "log_euclidean"]
        for name, interval in bootstrap_spearman(pose, distances, n_bootstrap, differences=pairs).items():
            result[name + "_spearman_ci"] = interval
    result["translation_scale"] = scale
    result["n_images"] = int(features.shape[0])
    return result


def plot_alignment(result: dict, path: str | Path, title: str = "Pose-representation alignment") -> Path:
    """Figure 1 as a PNG: per pose-distance bin, the Log-Euclidean distance between spatial covariances
    (red) and the cosine / Euclidean distances between flattened features (blue), each divided by its mean
    over the bins so that their growth is comparable on one axis (the raw values are in the legend)."""
    from cov2pose.viz.curves import pyplot, save_figure

    plt = pyplot()
    x = np.asarray(result["centers"])
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    styles = {
        "log_euclidean": ("o-", "tab:red", "Log-Euclidean, spatial covariances"),
        "cosine": ("s-", "tab:blue", "cosine, flattened features"),
        "euclidean": ("^--", "tab:cyan", "Euclidean, flattened features"),
    }
    for name, (marker, color, label) in styles.items():
        y = np.array([np.nan if v is None else v for v in result[name]], dtype=float)
        mean = np.nanmean(y)
        ax.plot(
            x,
            y / mean,
            marker,
            color=color,
            label=f"{label} (mean {mean:.3g}; Spearman {result[name + '_spearman']:.2f})",
        )
    ax.axhline(1.0, color="0.7", lw=0.8)
    ax.set_xlabel("SE(3) distance between ground-truth poses (bin centre)")
    ax.set_ylabel("mean distance in the bin / mean over bins")
    ax.legend(loc="upper left", fontsize=7.5)
    ax.set_title(f"{title} ({result.get('n_images', '?')} images)", fontsize=9)
    return save_figure(fig, path)


def features_and_poses(backbone, dataset, batch_size: int = 8, max_images: int | None = None, progress=True):
    """Backbone features (M, C, h, w) and poses R (M, 3, 3), t (M, 3) of (up to ``max_images``, evenly
    spread) images of a dataset with ``poses()``, such as :class:`~cov2pose.data.bop.BOPObjectDataset`."""
    from cov2pose.models.features import extract_features

    n = len(dataset) if max_images is None else min(len(dataset), max_images)
    picks = np.linspace(0, len(dataset) - 1, n).round().astype(int) if n < len(dataset) else np.arange(n)
    features = extract_features(backbone, dataset, batch_size, indices=picks.tolist(), progress=progress)
    R, t = dataset.poses()
    # float32, as the samples carry them (data.base.pose_sample)
    return (
        features,
        torch.as_tensor(R[picks], dtype=torch.float32),
        torch.as_tensor(t[picks], dtype=torch.float32),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="The Figure 1 study on a BOP object (cov2pose.analysis)")
    parser.add_argument("--data", required=True, help="BOP dataset root")
    parser.add_argument("--split", default="train", help="split folder (default: train)")
    parser.add_argument("--obj-id", type=int, required=True)
    parser.add_argument("--out", default="figure1", help="output folder")
    parser.add_argument("--backbone", default="efficientnet_lite0")
    parser.add_argument("--pretrained", default="imagenet-lite0", help="true, false or imagenet-lite0")
    parser.add_argument("--weights", default=None, help="local backbone weights file")
    parser.add_argument("--input-size", type=int, default=544)
    parser.add_argument("--max-images", type=int, default=200)
    parser.add_argument("--bins", type=int, default=10)
    args = parser.parse_args(argv)

    from cov2pose.data.bop import BOPObjectDataset
    from cov2pose.data.transforms import PoseTransform
    from cov2pose.models import create_backbone

    pretrained = {"true": True, "false": False}.get(str(args.pretrained).lower(), args.pretrained)
    backbone = create_backbone(args.backbone, pretrained=pretrained, weights=args.weights)
    transform = PoseTransform(args.input_size, mean=backbone.mean, std=backbone.std)
    dataset = BOPObjectDataset(args.data, args.split, args.obj_id, transform=transform)
    features, R, t = features_and_poses(backbone, dataset, max_images=args.max_images)
    result = pose_representation_alignment(features, R, t, n_bins=args.bins)
    result.update(
        backbone=args.backbone, pretrained=str(args.pretrained), split=args.split, obj_id=args.obj_id
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    clean = {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in result.items()}
    write_text_atomic(out / "figure1.json", json.dumps(clean, indent=2) + "\n")
    png = plot_alignment(result, out / "figure1.png", title=f"obj {args.obj_id}, {args.backbone}")
    print(f"wrote {png} and {out / 'figure1.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
