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


def _synthesise(cfg: dict[str, Any], data_dir: Path, progress: bool) -> bool:
    """Render the dataset unless ``data_dir`` holds one made with the same settings; True if rendered."""
    from cov2pose.data.synthetic import generate_dataset

    synth = cfg["synth"]
    settings = {**synth, "seed": cfg["seed"]}
    stamp = data_dir / "demo_synth.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == json.loads(json.dumps(settings)):
        return False
    generate_dataset(
        data_dir,
        objects=synth["objects"],
        n_train=int(synth["n_train"]),
        n_test=int(synth["n_test"]),
        seed=int(cfg["seed"]),
        width=int(synth["width"]),
        height=int(synth["height"]),
        occluders=int(synth["occluders"]),
        workers=int(synth["workers"]),
        overwrite=True,
        progress=progress,
        scene=dict(synth["scene"]) or None,
        write_depth=False,
    )
    stamp.write_text(json.dumps(settings, indent=2) + "\n")
    return True


def run_demo(
    out: str | Path = "cov2pose-demo",
    quick: bool = False,
    overrides: Sequence[str] = (),
    progress: bool = True,
) -> dict[str, Any]:
    """Run the demo; returns the metrics written to ``out/metrics.json``."""
    from cov2pose.engine.config import load_config
    from cov2pose.engine.evaluation import evaluate, render_report
    from cov2pose.engine.training import train

    out = Path(out).resolve()
    base = load_config("demo")
    quick_overrides = list(base["demo"]["quick"]) if quick else []
    cfg = load_config(
        "demo",
        [
            *quick_overrides,
            *overrides,
            f"data.root={out / 'data'}",
            f"trainer.out_dir={out / 'run'}",
            f"trainer.progress_bar={str(progress).lower()}",
        ],
    )
    from cov2pose.engine.config import check_backbone_name

    check_backbone_name(cfg["model"]["backbone"])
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
        raise RuntimeError(failed[0].message)

    tic = time.perf_counter()
    metrics = evaluate(out / "run", out / "data", out, split=cfg["data"]["test_split"], progress=progress)
    timing["evaluate"] = time.perf_counter() - tic
    timing["total"] = sum(timing.values())

    for result in results:
        curves = result.run_dir / "curves.png"
        if curves.is_file():
            shutil.copy(curves, out / "vis" / f"training_curves_obj{result.obj_id:06d}.png")
    metrics["demo"] = {"quick": quick, "config": "demo.yaml", "overrides": quick_overrides + list(overrides)}
    metrics["timing_s"] = {k: round(v, 1) for k, v in timing.items()}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    report = render_report(metrics)
    report += "\n## Demo run\n\n" + "\n".join(f"- {k}: {v:.1f} s" for k, v in timing.items()) + "\n"
    report += (
        "\nSettings: `configs/demo.yaml`"
        f"{' with --quick overrides ' + str(quick_overrides) if quick else ''}; "
        f"{cfg['synth']['n_train']} training / {cfg['synth']['n_test']} test images of "
        f"{cfg['synth']['width']}x{cfg['synth']['height']}, backbone {cfg['model']['backbone']} at "
        f"{cfg['model']['input_size'][1]}x{cfg['model']['input_size'][0]}, "
        f"{cfg['trainer']['max_epochs']} epochs.\n"
    )
    (out / "report.md").write_text(report)
    return metrics
