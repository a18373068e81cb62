"""The paper's Figure 1 study as a command: on the benchmark's views, with a fixed and a random background.

For each setting: ``images`` views of the benchmark's first object are rendered (training split, so every
image has a pose), the config's backbone (ImageNet-pretrained, no pose training) computes their feature
maps, and :func:`cov2pose.analysis.figure1.pose_representation_alignment` bins all pairs by SE(3)
distance. Output (``DIR``): ``figure1.json`` (bins, Spearman correlations with bootstrap intervals),
``figure1.md`` (the table and the verdict), ``figure1_<setting>.png``; the rendered data under ``data_*``.
With ``data`` given, a user's BOP dataset is studied instead (one setting, "given", its images as they are).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from cov2pose._files import write_text_atomic
from cov2pose.engine.config import Config

MARKER = ".cov2pose-figure1"
BACKGROUNDS = ("fixed", "random")
DISTANCES = ("log_euclidean", "cosine", "euclidean")


def _render(cfg: Config, root: Path, background: str, images: int, progress: bool) -> Path:
    from cov2pose.engine.config import apply_overrides
    from cov2pose.engine.studies.demo import synthesise_once

    first = (cfg.synth.objects or ["duck"])[0]
    overrides = [
        f"synth.objects=[{first}]",
        f"synth.n_train={images}",
        "synth.n_test=0",
        f"synth.scene.background={background}",
    ]
    synthesise_once(apply_overrides(cfg, overrides), root, progress)
    return root


def run_figure1(
    cfg: Config,
    out: str | Path,
    images: int = 200,
    bins: int = 10,
    bootstrap: int = 200,
    progress: bool = True,
    data: tuple[Path, str, int] | None = None,
) -> dict[str, Any]:
    """The study per background setting (or on ``data`` = (root, split, obj_id)); returns figure1.json."""
    from cov2pose.analysis.figure1 import features_and_poses, plot_alignment, pose_representation_alignment
    from cov2pose.data.bop import BOPObjectDataset
    from cov2pose.data.transforms import PoseTransform
    from cov2pose.engine.studies.demo import prepare_out_dir
    from cov2pose.models import create_backbone

    out = Path(out).resolve()
    prepare_out_dir(out, MARKER, "cov2pose figure1")  # figure1.json and .md: replaced atomically
    model = cfg.model
    backbone = create_backbone(model.backbone, pretrained=model.pretrained, weights=model.weights)
    transform = PoseTransform(model.input_size, mean=backbone.mean, std=backbone.std)
    if data is None:
        sources = {
            bg: (_render(cfg, out / f"data_{bg}", bg, images, progress), "train_pbr", 1) for bg in BACKGROUNDS
        }
    else:
        sources = {"given": data}
    results, feature_map = {}, None
    for name, (root, split, obj_id) in sources.items():
        dataset = BOPObjectDataset(root, split, obj_id, transform=transform)
        features, R, t = features_and_poses(backbone, dataset, max_images=images, progress=progress)
        feature_map = list(features.shape[-2:])
        result = pose_representation_alignment(features, R, t, n_bins=bins, n_bootstrap=bootstrap)
        result["verdict"] = verdict(result)
        results[name] = result
        title = f"{name} background, {model.backbone}, N = {feature_map[0] * feature_map[1]}"
        plot_alignment(result, out / f"figure1_{name}.png", title=title)
    summary = {
        "backbone": model.backbone,
        "input_size": list(model.input_size),
        "feature_map": feature_map,  # (h, w): the covariances are N x N, N = h * w
        "settings": results,
    }
    write_text_atomic(out / "figure1.json", json.dumps(_finite(summary), indent=2) + "\n")
    write_text_atomic(out / "figure1.md", render_figure1(summary))
    return summary


def verdict(result: dict[str, Any]) -> str:
    """Does the covariance distance follow the pose distance better than the flattened features do?
    "holds" needs the paired bootstrap interval of each difference in correlation above zero."""
    ours = result["log_euclidean_spearman"]
    others = [result[f"{name}_spearman"] for name in DISTANCES[1:]]
    if not np.isfinite(ours) or not all(ours > other for other in others):
        return "does not hold: a flattened-feature distance correlates at least as well"
    intervals = [
        ci for name in DISTANCES[1:] if (ci := result.get(f"{DISTANCES[0]}_minus_{name}_spearman_ci"))
    ]
    if len(intervals) == len(DISTANCES) - 1 and all(ci[0] > 0 for ci in intervals):
        return "holds: the covariance distance correlates best, beyond the paired bootstrap intervals"
    return "holds weakly: the covariance distance correlates best, within a paired bootstrap interval"


def render_figure1(summary: dict[str, Any]) -> str:
    h, w = summary["feature_map"]
    title = f"{summary['backbone']}, input {summary['input_size']}, feature map {h} x {w}: N = {h * w}"
    lines = [f"# Figure 1 study ({title})", ""]
    columns = [*DISTANCES, *(f"{DISTANCES[0]}_minus_{d}" for d in DISTANCES[1:])]
    header = " | ".join(f"Spearman {c.replace('_minus_', ' - ')} [95% CI]" for c in columns)
    lines += [f"| background | images | {header} | verdict |", "|" + "---|" * (len(columns) + 3)]
    for name, result in summary["settings"].items():
        values = {d: result[d + "_spearman"] for d in DISTANCES}
        values |= {f"{DISTANCES[0]}_minus_{d}": values[DISTANCES[0]] - values[d] for d in DISTANCES[1:]}
        cells = [_with_interval(values[c], result.get(c + "_spearman_ci")) for c in columns]
        lines.append(f"| {name} | {result['n_images']} | " + " | ".join(cells) + f" | {result['verdict']} |")
    return "\n".join(lines) + "\n"


def _with_interval(value: float, ci: list[float] | None) -> str:
    return f"{value:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")


def _finite(value: Any) -> Any:
    """JSON has no NaN: None in its place."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return None if isinstance(value, float) and not np.isfinite(value) else value
