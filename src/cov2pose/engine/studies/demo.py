"""The whole pipeline on a CPU: synthesise a BOP dataset, train, evaluate, report (``cov2pose demo``).

Everything comes from ``configs/demo.yaml`` (``demo.quick`` lists the overrides of ``--quick``), so the demo
is a config of the library, not separate code. Output (``DIR``, default ``./cov2pose-demo``)::

    DIR/data/          the synthetic BOP dataset
    DIR/run/           checkpoints (best.safetensors ...), logs, training curves
    DIR/results.csv    BOP19 results on the test split
    DIR/metrics.json   {"mean": {"add(-s)": %, ...}, "per_object": {"1": {...}}, "timing_s": {...}}
    DIR/report.md      the paper-style table, error statistics and timings
    DIR/vis/*.png      predicted (blue) and ground-truth (green) 3D boxes, accuracy and training curves

With ``demo.second_stage.enabled`` a second model per object is trained on crops around the first one's
estimates (:mod:`cov2pose.engine.studies.second_stage`): ``DIR/results.csv`` and metrics.json's scores are
then the second stage's, ``DIR/results_first_stage.csv`` and metrics.json's ``"first_stage"`` the first's,
``DIR/second_stage/`` holds the crops and the second models.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cov2pose._files import write_text_atomic
from cov2pose.engine.config import Config

MARKER = ".cov2pose-demo"


def prepare_out_dir(out: Path, marker: str, command: str) -> None:
    """The write rule of :mod:`cov2pose._files` for ``command`` (``"cov2pose demo"``): refuse a non-empty
    folder it did not write, mark one it may write. ``marker``: the command's own marker file of before
    the one ``.cov2pose.json`` (a folder with only the old one is still the command's; it is no longer
    written)."""
    from cov2pose._files import claim_output_dir

    def marked(folder: Path) -> bool:
        return (folder / marker).is_file()

    claim_output_dir(out, command.removeprefix("cov2pose "), legacy=marked)


def synthesise_once(cfg: Config, data_dir: Path, progress: bool) -> bool:
    """Render the config's synthetic dataset unless ``data_dir`` holds one made with the same settings
    (a stamp file of the synth section and seed); True if rendered."""
    from cov2pose.data.synthetic import generate_dataset

    settings = {**cfg.synth.to_dict(), "seed": cfg.seed}  # write_depth is in the synth section
    stamp = data_dir / "demo_synth.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == settings:
        return False
    generate_dataset(
        data_dir, cfg.synth.spec(cfg.seed), workers=cfg.synth.workers, overwrite=True, progress=progress
    )
    write_text_atomic(stamp, json.dumps(settings, indent=2) + "\n")
    return True


@dataclass(frozen=True)
class Pipeline:
    """A shipped config with a synth section, run end to end by one command."""

    config: str  # the shipped config's name
    command: str  # the command that runs it (error messages, the folder marker)
    marker: str  # the file that marks an output folder as written by that command


DEMO = Pipeline("demo", "cov2pose demo", MARKER)
BENCHMARK = Pipeline("benchmark", "cov2pose benchmark", ".cov2pose-benchmark")
OUTPUTS = (
    "run",
    "vis",
    "results.csv",
    "metrics.json",
    "report.md",
    "second_stage",
    "results_first_stage.csv",
    "results_second_stage.csv",  # the second stage's poses before results.csv held them: a rerun clears it
)


def demo_config(
    out: Path,
    quick_overrides: Sequence[str],
    overrides: Sequence[str],
    progress: bool,
    pipeline: Pipeline = DEMO,
) -> Config:
    """The pipeline's config with ``quick_overrides``, ``overrides``, and the folders under ``out``; with
    the second stage on, ``demo.second_stage.first_stage_overrides`` come first (the first stage's share)."""
    from cov2pose.engine.studies.second_stage import first_stage_config

    folders = [f"data.root={out / 'data'}", f"trainer.out_dir={out / 'run'}"]
    return first_stage_config(
        pipeline.config,
        [*quick_overrides, *overrides],
        [*folders, f"trainer.progress_bar={str(progress).lower()}"],
    )


def run_demo(
    out: str | Path = "cov2pose-demo",
    quick: bool = False,
    overrides: Sequence[str] = (),
    progress: bool = True,
    pipeline: Pipeline = DEMO,
) -> dict[str, Any]:
    """Render, train (one model per object), evaluate; returns the metrics written to ``out/metrics.json``.

    ``pipeline``: :data:`DEMO` (``configs/demo.yaml``) or :data:`BENCHMARK` (``configs/benchmark.yaml``).
    """
    from cov2pose._files import keeping_previous
    from cov2pose.engine.config import load_config

    out = Path(out).resolve()
    quick_overrides = list(load_config(pipeline.config).demo.quick) if quick else []
    cfg = demo_config(out, quick_overrides, overrides, progress, pipeline)  # bad overrides fail before writes
    prepare_out_dir(out, pipeline.marker, pipeline.command)
    with keeping_previous(out, OUTPUTS):  # a failed run leaves the previous run's results in place
        return _run_pipeline(cfg, out, quick, quick_overrides, overrides, progress, pipeline)


def _run_pipeline(cfg, out: Path, quick, quick_overrides, overrides, progress, pipeline) -> dict[str, Any]:
    """Render (unless the data is there), train, evaluate into ``out``; write metrics.json and report.md."""
    timing: dict[str, float] = {}
    tic = time.perf_counter()
    rendered = synthesise_once(cfg, out / "data", progress)
    timing["synthesise" if rendered else "synthesise (reused)"] = time.perf_counter() - tic
    metrics = train_and_evaluate(
        cfg, out, (pipeline.config, [*quick_overrides, *overrides]), progress, timing
    )
    metrics["demo"] = {
        "quick": quick,
        "config": f"{pipeline.config}.yaml",
        "overrides": quick_overrides + list(overrides),
    }
    metrics["timing_s"] = {k: round(v, 1) for k, v in timing.items()}
    metrics["dataset_digest"] = recorded_dataset_digest(out / "data")
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    write_text_atomic(
        out / "report.md", _demo_report(cfg, metrics, quick_overrides if quick else None, timing, pipeline)
    )
    return metrics


def train_and_evaluate(
    cfg: Config,
    out: Path,
    stage_config: tuple[str, Sequence[str]],
    progress: bool,
    timing: dict[str, float],
) -> dict[str, Any]:
    """Train every object (into ``out/run``), evaluate on ``cfg.data.root``'s test split into ``out``; with
    ``demo.second_stage.enabled`` the second stage follows (``stage_config``: the config name and overrides
    its training starts from). Returns the metrics; ``timing`` gets each step's seconds and "total"."""
    from cov2pose.engine.inference.evaluation import evaluate
    from cov2pose.engine.training.datamodule import check_data_root

    results = _train_timed(cfg, timing)
    tic = time.perf_counter()
    data = check_data_root(cfg.data.root)
    metrics = evaluate(out / "run", data, out, split=cfg.data.test_split, progress=progress)
    timing["evaluate"] = time.perf_counter() - tic
    if cfg.demo.second_stage.enabled:
        from cov2pose.engine.studies.second_stage import FIRST_RESULTS, run_second_stage, two_stage_metrics

        tic = time.perf_counter()
        os.replace(out / "results.csv", out / FIRST_RESULTS)
        second = run_second_stage(cfg, out, *stage_config, progress)
        metrics = two_stage_metrics(cfg, out, metrics, second)
        timing["second stage"] = time.perf_counter() - tic
    timing["total"] = sum(v for k, v in timing.items() if k != "train")
    for result in results:
        curves = result.run_dir / "curves.png"
        if curves.is_file():
            shutil.copy(curves, out / "vis" / f"training_curves_obj{result.obj_id:06d}.png")
    return metrics


def recorded_dataset_digest(data_dir: Path) -> dict[str, Any] | None:
    """The digest of the rendered files that the generator wrote into dataset_info.json (None if absent:
    a dataset rendered before digests were recorded)."""
    try:
        return json.loads((data_dir / "dataset_info.json").read_text(encoding="utf-8")).get("digest")
    except (OSError, ValueError):
        return None


def _train_timed(cfg: Config, timing: dict[str, float]) -> list:
    """Train every object; ``timing`` gets "train" (all) and "train obj N" (the first includes caching)."""
    from cov2pose.engine.training.run import TrainingFailed, train

    results = train(cfg)
    for result in results:
        timing[f"train obj {result.obj_id}"] = result.seconds
    timing["train"] = sum(r.seconds for r in results)
    failed = [r for r in results if r.status != "finished"]
    if failed:
        raise TrainingFailed(failed[0].message)
    return results


def _demo_report(
    cfg: Config,
    metrics: dict[str, Any],
    quick_overrides: list[str] | None,
    timing: dict,
    pipeline: Pipeline = DEMO,
) -> str:
    from cov2pose.engine.inference.evaluation import render_report

    synth, model = cfg.synth, cfg.model
    report = render_report(metrics)
    if "second_stage" in metrics:
        from cov2pose.engine.studies.second_stage import second_stage_report

        report += second_stage_report(metrics)
    report += f"\n## `{pipeline.command}` run\n\n"
    report += "\n".join(f"- {k}: {v:.1f} s" for k, v in timing.items()) + "\n"
    digest = metrics.get("dataset_digest") or {}
    report += (
        f"\nRendered data: SHA-256 `{digest.get('sha256', 'not recorded')}` over {digest.get('files', '?')} "
        "files (dataset_info.json); two machines with the same digest trained on the same images.\n"
    )
    report += (
        f"\nSettings: `configs/{pipeline.config}.yaml`"
        f"{'' if quick_overrides is None else ' with --quick overrides ' + str(quick_overrides)}; "
        f"{synth.n_train} training / {synth.n_test} test images of {synth.width}x{synth.height}, "
        f"objects {', '.join(synth.objects or ['(generator default)'])}; backbone {model.backbone} at "
        f"{model.input_size[1]}x{model.input_size[0]}, {model.trainable_stages} trainable stage(s), "
        f"{cfg.optim.schedule} schedule, lr {cfg.optim.lr:g}, loss {cfg.loss.kind}, "
        f"{cfg.trainer.max_epochs} epochs.\n"
    )
    return report
