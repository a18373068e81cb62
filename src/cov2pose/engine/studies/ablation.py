"""The paper's ablations and the symmetry pilot: variants x seeds on one benchmark (``cov2pose ablate``).

A *study* is a set of named variants, each a list of dotted overrides of one base config (a head or loss
switch, never a copied YAML). Every run of a study gets the same data (rendered once), the same trainable
backbone part, epochs and learning rates, and one shared feature cache (``data.cache_dir``), so the frozen
backbone prefix runs once for the whole study. Output (``DIR``)::

    DIR/data/                          the benchmark's synthetic BOP dataset (rendered once)
    DIR/feature_cache/                 frozen-prefix features shared by every run
    DIR/runs/VARIANT/seedS/            checkpoints, logs, results.csv (BOP19), metrics.json, report.md
    DIR/study.json, DIR/study.md       mean +- std over seeds per variant and per object, the paper's numbers
    DIR/study.png                      the same as bars with error bars

Resumable: a run whose ``metrics.json`` exists is not run again; an interrupted one resumes from its
``last.ckpt`` (``trainer.resume=auto``).
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cov2pose._files import write_text_atomic
from cov2pose.engine.config import PAPER_VARIANTS, Config

MARKER = ".cov2pose-study"


@dataclass(frozen=True)
class Study:
    """Variants (name -> overrides of the base config), the score compared, the paper's values (LM-O, %)."""

    variants: dict[str, tuple[str, ...]]
    metric: str
    # per variant, what the CPU benchmark's backbone needs beyond the variant itself
    sizes: dict[str, tuple[str, ...]] = field(default_factory=dict)
    paper: dict[str, float] = field(default_factory=dict)
    paper_table: str = ""
    symmetric_objects_only: bool = False


STUDIES: dict[str, Study] = {
    "paper": Study(
        variants=PAPER_VARIANTS,  # the same as the shipped lmo_* configs
        metric="add(-s)",
        # EfficientNet-Lite0's 1280 channels; the first BiMap goes to 64 (auto: 256) so that ReEig's
        # eigendecompositions stay affordable on a CPU (the paper gives no intermediate sizes)
        sizes={"B_channel_covariance": ("model.spd_dims=[1280,64,16,8,4]",)},
        paper={
            "full": 76.8,
            "C_log_tangent_loss": 72.3,
            "B_channel_covariance": 70.9,
            "euler_spd3": 70.9,
            "A_euclidean_mlp": 31.0,
        },
        paper_table="Tables 4 and 5 (LM-O, ADD(-S) %)",
    ),
    "symmetry": Study(
        variants={
            "geodesic_loss": ("loss.kind=pose",),
            "point_loss_add_s": ("loss.kind=points", "loss.translation_weight=1"),  # no translation term
            "symmetry_aware_loss": ("loss.kind=symmetric",),
        },
        metric="add-s",
        paper_table="supplementary, symmetry pilot (ADD-S)",
        symmetric_objects_only=True,
    ),
}

# The CPU recipe (issue 8): what trains, with which schedule, against the first-order head, same budget.
STUDIES["recipe"] = Study(
    variants={
        "spd_k1_plateau_lr3e-3": ("model.trainable_stages=1", "optim.schedule=plateau", "optim.lr=3e-3"),
        "spd_k1_cosine": ("model.trainable_stages=1",),
        "spd_k2_cosine": ("model.trainable_stages=2",),
        "spd_k2_constant_lr": ("model.trainable_stages=2", "optim.schedule=plateau"),  # never fires: constant
        "spd_k2_cosine_trace": ("model.trainable_stages=2", "model.cov_normalize=trace"),
        "spd_k3_cosine": ("model.trainable_stages=3",),
        "gap_mlp_k1_cosine": ("model.trainable_stages=1", "model.head=gap_mlp"),
        "gap_mlp_k2_cosine": ("model.trainable_stages=2", "model.head=gap_mlp"),
        "gap_mlp_k3_cosine": ("model.trainable_stages=3", "model.head=gap_mlp"),
    },
    metric="add(-s)",
    paper_table="the CPU recipe (not in the paper)",
)

# the paper's ordering of the ablation: Full > C > B ~ Euler > A
PAPER_ORDER = ("full", "C_log_tangent_loss", "B_channel_covariance", "euler_spd3", "A_euclidean_mlp")


def study_configs(
    base: Config, study: Study, variants: Sequence[str], seeds: Sequence[int], out: Path
) -> dict[tuple[str, int], Config]:
    """One config per (variant, seed): the base config, the variant's overrides, the study's folders."""
    from cov2pose.engine.config import apply_overrides

    unknown = [v for v in variants if v not in study.variants]
    if unknown:
        raise ValueError(
            f"--variants {' '.join(unknown)}: unknown; expected some of {', '.join(study.variants)}"
        )
    shared = [f"data.root={out / 'data'}", f"data.cache_dir={out / 'feature_cache'}", "trainer.resume=auto"]
    return {
        (variant, seed): apply_overrides(
            base,
            [
                *study.variants[variant],
                *study.sizes.get(variant, ()),
                *shared,
                f"seed={seed}",
                f"trainer.out_dir={out / 'runs' / variant / f'seed{seed}'}",
            ],
        )
        for seed in seeds  # seed-major: an interrupted study has every variant at its first seeds
        for variant in variants
    }


def run_one(cfg: Config, progress: bool) -> dict[str, Any]:
    """Train and evaluate one run (or read its finished metrics): metrics.json plus train time, ReEig use."""
    from cov2pose.engine.inference.evaluation import evaluate
    from cov2pose.engine.training.run import TrainingFailed, train

    run_dir = Path(cfg.trainer.out_dir)
    done = run_dir / "metrics.json"
    if done.is_file():
        return json.loads(done.read_text())
    tic = time.perf_counter()
    results = train(cfg)
    train_s = time.perf_counter() - tic
    failed = [r for r in results if r.status != "finished"]
    if failed:
        raise TrainingFailed(f"{run_dir}: {failed[0].message}")
    assert cfg.data.root is not None  # study_configs sets it
    metrics = evaluate(
        run_dir, cfg.data.root, run_dir, split=cfg.data.test_split, num_vis=2, progress=progress
    )
    metrics["train_s"] = round(train_s, 1)
    metrics["inference_ms_per_image"] = _mean_inference_ms(run_dir / "results.csv")
    metrics["reeig_lifted_fraction"] = {str(r.obj_id): _last_lifted_fraction(r.run_dir) for r in results}
    write_text_atomic(done, json.dumps(metrics, indent=2) + "\n")
    return metrics


def _mean_inference_ms(results_csv: Path) -> float:
    with results_csv.open() as f:
        times = [float(row["time"]) for row in csv.DictReader(f)]
    return round(1000.0 * float(np.mean(times)), 2) if times else float("nan")


def _last_lifted_fraction(run_dir: Path) -> float | None:
    """Mean over ReEig layers of the fraction of eigenvalues lifted, over the last tenth of logged steps."""
    logs = sorted((run_dir / "logs" / "csv").glob("version_*/metrics.csv"))
    if not logs:
        return None
    with logs[-1].open() as f:
        rows = list(csv.DictReader(f))
    keys = [k for k in (rows[0] if rows else {}) if k.startswith("reeig/lifted_")]
    per_step = [
        np.mean([float(row[k]) for k in keys]) for row in rows if keys and all(row.get(k) for k in keys)
    ]
    if not per_step:
        return None
    return round(float(np.mean(per_step[-max(1, len(per_step) // 10) :])), 4)


def run_study(
    base: Config,
    study_name: str,
    out: str | Path,
    seeds: Sequence[int] = (0, 1, 2),
    variants: Sequence[str] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Render the base config's synthetic data once, run every (variant, seed), write the tables and plot."""
    from cov2pose.engine.studies.demo import prepare_out_dir, synthesise_once

    study = STUDIES[study_name]
    out = Path(out).resolve()
    variants = list(variants or study.variants)
    configs = study_configs(base, study, variants, seeds, out)  # a bad variant fails before any write
    prepare_out_dir(out, MARKER, "cov2pose ablate")
    synthesise_once(next(iter(configs.values())), out / "data", progress)
    if study.symmetric_objects_only:
        configs = {key: _with_symmetric_objects(cfg) for key, cfg in configs.items()}
    runs = {}
    for index, ((variant, seed), cfg) in enumerate(configs.items(), 1):
        print(f"cov2pose ablate: run {index}/{len(configs)}: {variant}, seed {seed}", flush=True)
        runs[(variant, seed)] = run_one(cfg, progress)
    table = summarise_study(study, runs)
    write_text_atomic(out / "study.json", json.dumps(table, indent=2) + "\n")
    write_text_atomic(out / "study.md", render_study(study_name, study, table))
    plot_study(table, study.metric, out / "study.png")
    return table


def _with_symmetric_objects(cfg: Config) -> Config:
    from cov2pose.data.bop_io import load_models_info
    from cov2pose.engine.config import apply_overrides

    assert cfg.data.root is not None  # study_configs sets it
    info = load_models_info(Path(cfg.data.root))
    symmetric = [obj for obj in cfg.data.objects if _is_symmetric(info.get(obj, {}))]
    if not symmetric:
        raise ValueError(
            f"{cfg.data.root}/models/models_info.json: none of objects {list(cfg.data.objects)} "
            "declares a symmetry; the symmetry study needs one"
        )
    return apply_overrides(cfg, [f"data.objects={symmetric}"])


def _is_symmetric(info: dict[str, Any]) -> bool:
    return bool(info.get("symmetries_discrete") or info.get("symmetries_continuous"))


def _mean_std(values: Sequence[float]) -> dict[str, float]:
    array = np.asarray(values, dtype=np.float64)
    std = float(array.std(ddof=1)) if len(array) > 1 else 0.0
    return {"mean": round(float(array.mean()), 2), "std": round(std, 2)}


def _variant_summary(study: Study, name: str, runs: list[dict[str, Any]]) -> dict[str, Any]:
    metric = study.metric
    objects = sorted(runs[0]["per_object"], key=int)
    lifted = [f for r in runs for f in (r.get("reeig_lifted_fraction") or {}).values() if f is not None]
    return {
        "seeds": len(runs),
        metric: _mean_std([r["mean"][metric] for r in runs]),
        "per_seed": [round(r["mean"][metric], 2) for r in runs],
        "per_object": {obj: _mean_std([r["per_object"][obj][metric] for r in runs]) for obj in objects},
        "rotation_error_deg_mean": _mean_std([r["mean"]["rotation_error_deg_mean"] for r in runs]),
        "translation_error_mm_mean": _mean_std([r["mean"]["translation_error_mm_mean"] for r in runs]),
        "train_s": _mean_std([r.get("train_s", float("nan")) for r in runs]),
        "inference_ms_per_image": _mean_std([r.get("inference_ms_per_image", float("nan")) for r in runs]),
        "reeig_lifted_fraction": round(float(np.mean(lifted)), 4) if lifted else None,
        "paper": study.paper.get(name),
    }


def summarise_study(study: Study, runs: dict[tuple[str, int], dict[str, Any]]) -> dict[str, Any]:
    """Per variant mean +- std over seeds (and per object); the paper's ordering checked pair by pair."""
    names = list(dict.fromkeys(variant for variant, _ in runs))
    variants = {
        name: _variant_summary(study, name, [m for (v, _), m in runs.items() if v == name]) for name in names
    }
    return {"metric": study.metric, "variants": variants, "ordering": _ordering(variants, study.metric)}


def _ordering(variants: dict[str, Any], metric: str) -> list[dict[str, Any]]:
    """Each consecutive pair of the paper's order present here: the gap, and whether it exceeds the
    spread (the sum of the two standard deviations over seeds)."""
    present = [name for name in PAPER_ORDER if name in variants]
    pairs = []
    for better, worse in zip(present, present[1:], strict=False):
        a, b = variants[better][metric], variants[worse][metric]
        gap = round(a["mean"] - b["mean"], 2)
        pairs.append(
            {
                "pair": f"{better} > {worse}",
                "gap": gap,
                "holds": gap > 0,
                "exceeds_spread": abs(gap) > a["std"] + b["std"],
            }
        )
    return pairs


def render_study(study_name: str, study: Study, table: dict[str, Any]) -> str:
    """The study table in Markdown: variant, ours (mean +- std, per object), the paper's value."""
    metric = table["metric"]
    variants = table["variants"]
    objects = list(next(iter(variants.values()))["per_object"])
    head = [
        "variant",
        f"{metric} % (mean ± std)",
        *[f"obj {o}" for o in objects],
        "rot ° mean",
        "trans mm mean",
        "train s",
        "infer ms/img",
        "ReEig lifted",
        "paper",
    ]
    lines = [
        f"# Study `{study_name}`: {study.paper_table or metric}",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for name, v in variants.items():
        cells = [
            name,
            _pm(v[metric]),
            *[_pm(v["per_object"][o]) for o in objects],
            _pm(v["rotation_error_deg_mean"]),
            _pm(v["translation_error_mm_mean"]),
            f"{v['train_s']['mean']:.0f}",
            f"{v['inference_ms_per_image']['mean']:.1f}",
            "-" if v["reeig_lifted_fraction"] is None else f"{v['reeig_lifted_fraction']:.3f}",
            "-" if v["paper"] is None else f"{v['paper']:.1f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    seeds = sorted({v["seeds"] for v in variants.values()})
    lines += ["", f"Seeds per variant: {', '.join(map(str, seeds))}; ± is the standard deviation over seeds."]
    if table["ordering"]:
        lines += [
            "",
            "The paper's ordering, pair by pair (a gap 'exceeds the spread' when it is larger than the "
            "sum of the two standard deviations):",
            "",
        ]
        for pair in table["ordering"]:
            verdict = "holds" if pair["holds"] else "does not hold"
            spread = "exceeds" if pair["exceeds_spread"] else "within"
            lines.append(f"- {pair['pair']}: gap {pair['gap']:+.1f} points, {verdict}, {spread} the spread")
    return "\n".join(lines) + "\n"


def _pm(value: dict[str, float]) -> str:
    return f"{value['mean']:.1f} ± {value['std']:.1f}"


def plot_study(table: dict[str, Any], metric: str, path: Path) -> None:
    """Bars of the mean score per variant with the standard deviation over seeds, the paper's as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cov2pose.viz.curves import save_figure

    names = list(table["variants"])
    ours = [table["variants"][n][metric] for n in names]
    fig, ax = plt.subplots(figsize=(1.2 * len(names) + 2, 4))
    x = np.arange(len(names))
    ax.bar(x, [o["mean"] for o in ours], yerr=[o["std"] for o in ours], capsize=4, label="ours (mean ± std)")
    paper = [(i, table["variants"][n]["paper"]) for i, n in enumerate(names) if table["variants"][n]["paper"]]
    if paper:
        ax.plot(*zip(*paper, strict=True), "kD", label="paper (LM-O)")
    ax.set_xticks(x, names, rotation=30, ha="right")
    ax.set_ylabel(f"{metric} %")
    ax.legend()
    save_figure(fig, path, dpi=120)
