"""The whole pipeline on a CPU: synthesise a BOP dataset, train, evaluate, report (``cov2pose demo``).

Everything comes from ``configs/demo.yaml`` (``demo.quick`` lists the overrides of ``--quick``), so the demo
is a config of the library, not separate code. Output (``DIR``, default ``./cov2pose-demo``)::

    DIR/data/          the synthetic BOP dataset
    DIR/run/           checkpoints (best.safetensors ...), logs, training curves
    DIR/results.csv    BOP19 results on the test split
    DIR/metrics.json   {"mean": {"add(-s)": %, ...}, "per_object": {"1": {...}}, "timing_s": {...}}
    DIR/report.md      the paper-style table, error statistics and timings
    DIR/vis/*.png      predicted (blue) and ground-truth (green) 3D boxes, accuracy and training curves
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cov2pose.engine.config import Config

MARKER = ".cov2pose-demo"


def _prepare_out_dir(out: Path) -> None:
    """Refuse a non-empty directory that a demo did not write; clear the outputs of a previous demo."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise FileExistsError(
            f"--out {out}: directory is not empty and was not written by `cov2pose demo`; "
            "choose another --out (nothing was changed)"
        )
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("written by cov2pose demo; `cov2pose demo` may replace this folder's content\n")
    for name in ("run", "vis"):
        if (out / name).is_dir():
            shutil.rmtree(out / name)
    for name in ("results.csv", "metrics.json", "report.md"):
        (out / name).unlink(missing_ok=True)


def _synthesise(cfg: Config, data_dir: Path, progress: bool) -> bool:
    """Render the dataset unless ``data_dir`` holds one made with the same settings; True if rendered."""
    from cov2pose.data.synthetic import SynthSpec, generate_dataset

    settings = {**cfg.synth.to_dict(), "seed": cfg.seed}
    stamp = data_dir / "demo_synth.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == settings:
        return False
    spec_fields = {k: v for k, v in settings.items() if k != "workers"}  # the synth section, as the spec
    spec = SynthSpec(**spec_fields, write_depth=False)
    generate_dataset(data_dir, spec, workers=cfg.synth.workers, overwrite=True, progress=progress)
    stamp.write_text(json.dumps(settings, indent=2) + "\n")
    return True


def demo_config(
    out: Path, quick_overrides: Sequence[str], overrides: Sequence[str], progress: bool
) -> Config:
    """configs/demo.yaml with ``quick_overrides``, ``overrides``, and the folders under ``out``."""
    from cov2pose.engine.config import load_config

    folders = [f"data.root={out / 'data'}", f"trainer.out_dir={out / 'run'}"]
    return load_config(
        "demo", [*quick_overrides, *overrides, *folders, f"trainer.progress_bar={str(progress).lower()}"]
    )


def run_demo(
    out: str | Path = "cov2pose-demo",
    quick: bool = False,
    overrides: Sequence[str] = (),
    progress: bool = True,
) -> dict[str, Any]:
    """Run the demo; returns the metrics written to ``out/metrics.json``."""
    from cov2pose.engine.config import load_config
    from cov2pose.engine.evaluation import evaluate
    from cov2pose.engine.training import TrainingFailed, train

    out = Path(out).resolve()
    quick_overrides = list(load_config("demo").demo.quick) if quick else []
    cfg = demo_config(out, quick_overrides, overrides, progress)  # a bad override fails before any write
    _prepare_out_dir(out)
    timing: dict[str, float] = {}

    tic = time.perf_counter()
    rendered = _synthesise(cfg, out / "data", progress)
    timing["synthesise" if rendered else "synthesise (reused)"] = time.perf_counter() - tic

    tic = time.perf_counter()
    results = train(cfg)
    timing["train"] = time.perf_counter() - tic
    failed = [r for r in results if r.status != "finished"]
    if failed:
        raise TrainingFailed(failed[0].message)

    tic = time.perf_counter()
    metrics = evaluate(out / "run", out / "data", out, split=cfg.data.test_split, progress=progress)
    timing["evaluate"] = time.perf_counter() - tic
    timing["total"] = sum(timing.values())

    for result in results:
        curves = result.run_dir / "curves.png"
        if curves.is_file():
            shutil.copy(curves, out / "vis" / f"training_curves_obj{result.obj_id:06d}.png")
    metrics["demo"] = {"quick": quick, "config": "demo.yaml", "overrides": quick_overrides + list(overrides)}
    metrics["timing_s"] = {k: round(v, 1) for k, v in timing.items()}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "report.md").write_text(_demo_report(cfg, metrics, quick_overrides if quick else None, timing))
    return metrics


def _demo_report(
    cfg: Config, metrics: dict[str, Any], quick_overrides: list[str] | None, timing: dict
) -> str:
    from cov2pose.engine.evaluation import render_report

    synth, model = cfg.synth, cfg.model
    report = render_report(metrics)
    report += "\n## Demo run\n\n" + "\n".join(f"- {k}: {v:.1f} s" for k, v in timing.items()) + "\n"
    report += (
        "\nSettings: `configs/demo.yaml`"
        f"{'' if quick_overrides is None else ' with --quick overrides ' + str(quick_overrides)}; "
        f"{synth.n_train} training / {synth.n_test} test images of {synth.width}x{synth.height}, backbone "
        f"{model.backbone} at {model.input_size[1]}x{model.input_size[0]}, {cfg.trainer.max_epochs} epochs.\n"
    )
    return report
