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
    from cov2pose.engine.demo import synthesise_once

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
    from cov2pose.engine.demo import prepare_out_dir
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
    results = {}
    for name, (root, split, obj_id) in sources.items():
        dataset = BOPObjectDataset(root, split, obj_id, transform=transform)
        features, R, t = features_and_poses(backbone, dataset, max_images=images, progress=progress)
        result = pose_representation_alignment(features, R, t, n_bins=bins, n_bootstrap=bootstrap)
        result["verdict"] = verdict(result)
        results[name] = result
        plot_alignment(result, out / f"figure1_{name}.png", title=f"{name} background, {model.backbone}")
    summary = {"backbone": model.backbone, "input_size": list(model.input_size), "settings": results}
    write_text_atomic(out / "figure1.json", json.dumps(_finite(summary), indent=2) + "\n")
    write_text_atomic(out / "figure1.md", render_figure1(summary))
    return summary


def verdict(result: dict[str, Any]) -> str:
    """Does the covariance distance follow the pose distance better than the flattened features do?"""
    ours = result["log_euclidean_spearman"]
    others = [result[f"{name}_spearman"] for name in DISTANCES[1:]]
    if not np.isfinite(ours) or not all(ours > other for other in others):
        return "does not hold: a flattened-feature distance correlates at least as well"
    intervals = [ci for name in DISTANCES if (ci := result.get(f"{name}_spearman_ci"))]
    if len(intervals) == len(DISTANCES) and all(intervals[0][0] > ci[1] for ci in intervals[1:]):
        return "holds: the covariance distance correlates best, its bootstrap interval above the others'"
    return "holds weakly: the covariance distance correlates best, but the bootstrap intervals overlap"


def render_figure1(summary: dict[str, Any]) -> str:
    lines = [f"# Figure 1 study ({summary['backbone']}, input {summary['input_size']})", ""]
    lines += [
        "| background | images | " + " | ".join(f"Spearman {d} [95% CI]" for d in DISTANCES) + " | verdict |"
    ]
    lines += ["|" + "---|" * (len(DISTANCES) + 3)]
    for name, result in summary["settings"].items():
        cells = []
        for d in DISTANCES:
            ci = result.get(f"{d}_spearman_ci")
            cells.append(f"{result[d + '_spearman']:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else ""))
        lines.append(f"| {name} | {result['n_images']} | " + " | ".join(cells) + f" | {result['verdict']} |")
    return "\n".join(lines) + "\n"


def _finite(value: Any) -> Any:
    """JSON has no NaN: None in its place."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return None if isinstance(value, float) and not np.isfinite(value) else value
