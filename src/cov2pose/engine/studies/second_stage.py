"""A second stage for `cov2pose demo`, `benchmark` and `two-stage`: crops around the first model's estimates.

The whole-image model of the first stage is the detector (GDR-Net and CDPN crop around a detector's box and
zoom in; here no detector is trained apart): each test target's box is the object model projected at the
first stage's estimated pose (:func:`cov2pose.data.detections.detections_from_poses`). A second model per
object is trained on virtual-camera crops around the ground-truth boxes of the training images, their
centres jittered as a detector's boxes would be (:mod:`cov2pose.data.object_crop`), and evaluated on the
crops around the first stage's boxes; its poses are mapped back to the source images. Output under ``DIR``::

    DIR/results_first_stage.csv            the first stage's poses (BOP19)
    DIR/second_stage/boxes.json            the first stage's boxes (a BOP detections file)
    DIR/second_stage/obj_N/{crops,run,eval} the crops, the second model, its evaluation on the crops
    DIR/results.csv                        the second stage's poses in the source images (BOP19)

metrics.json's ``mean`` and ``per_object`` score ``DIR/results.csv`` on the source images
(:func:`cov2pose.engine.inference.scoring.score_results`: ADD(-S), the errors, AR with MSPD in the source
pixels; a target without a box is a miss), ``first_stage`` holds the first stage's, ``second_stage`` how.

:func:`run_two_stage` (``cov2pose two-stage CONFIG``) runs both stages on any BOP dataset (``data.root``),
where ``demo`` and ``benchmark`` run them on the data they render.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cov2pose.engine.config import Config

FOLDER, FIRST_RESULTS = "second_stage", "results_first_stage.csv"
COMMAND = "two-stage"  # run_two_stage's output folders are marked as written by `cov2pose two-stage`


def first_stage_config(config: str, overrides: Sequence[str], after: Sequence[str]) -> Config:
    """``config`` with ``overrides``, then ``after`` (folders, progress); with the second stage on,
    ``demo.second_stage.first_stage_overrides`` (the first stage's share of the budget) come first, so
    that the command line's overrides win over them."""
    from cov2pose.engine.config import load_config

    stage = load_config(config, overrides).demo.second_stage
    first = list(stage.first_stage_overrides) if stage.enabled else []
    return load_config(config, [*first, *overrides, *after])


def two_stage_config(config: str, out: Path, overrides: Sequence[str], progress: bool) -> Config:
    """The first stage's config of :func:`run_two_stage`: ``config`` + ``overrides`` with the second stage
    on (:func:`first_stage_config`) and the training folder ``out/run``."""
    on = [*overrides, "demo.second_stage.enabled=true"]
    return first_stage_config(
        config, on, [f"trainer.out_dir={out / 'run'}", f"trainer.progress_bar={str(progress).lower()}"]
    )


def run_two_stage(
    config: str,
    out: str | Path,
    overrides: Sequence[str] = (),
    progress: bool = True,
    resume: bool = False,
) -> dict[str, Any]:
    """Both stages on the BOP dataset of ``config`` + ``overrides`` (``data.root``): a whole-image model per
    object (``out/run``), its test-split poses (``out/FIRST_RESULTS``) as the boxes of a crop model per
    object (``out/FOLDER``), whose poses in the source images are ``out/results.csv``. Writes metrics.json
    (see :func:`two_stage_metrics`) and report.md; returns the metrics.

    The run writes in place, as ``cov2pose train`` does, so that an interrupted run (Ctrl-C, SIGTERM, a
    killed session) keeps what it finished: a new run refuses a folder that holds a run's outputs;
    ``resume`` continues that run instead: every model trains on from its last whole epoch
    (``trainer.resume=auto``; a finished one is kept as it is, one with fewer epochs than the config's
    trains the rest), the evaluations run again, and the crops are made again only where the first
    stage's boxes changed (:func:`run_second_stage`)."""
    from cov2pose._files import claim_output_dir
    from cov2pose.engine.studies.demo import OUTPUTS, train_and_evaluate
    from cov2pose.engine.training.run import TrainingFailed, check_inputs

    out = Path(out).resolve()
    stage_overrides = [*overrides, "trainer.resume=auto"] if resume else list(overrides)
    cfg = two_stage_config(config, out, stage_overrides, progress)
    if cfg.data.kind != "bop":
        raise ValueError(f"data.kind={cfg.data.kind}: two stages need a BOP dataset (objects with 2D boxes)")
    check_inputs(cfg)  # the data root and objects, before anything is written
    claim_output_dir(out, COMMAND)  # refuses a folder another command wrote
    held = [name for name in OUTPUTS if (out / name).exists()]
    if held and not resume:
        raise FileExistsError(
            f"--out {out} holds a two-stage run ({', '.join(held)}); pass --resume to continue it, or choose "
            "another --out (nothing was overwritten)"
        )
    timing: dict[str, float] = {}
    try:
        metrics = train_and_evaluate(cfg, out, (config, stage_overrides), progress, timing)
    except TrainingFailed as exc:
        raise TrainingFailed(f"{exc} (`cov2pose {COMMAND} ... --resume` continues the whole run)") from exc
    metrics["two_stage"] = {"config": config, "overrides": list(overrides), "data": cfg.data.root}
    metrics["two_stage"]["resumed"] = resume
    metrics["timing_s"] = {k: round(v, 1) for k, v in timing.items()}
    _write_two_stage_outputs(cfg, out, metrics)
    return metrics


def _write_two_stage_outputs(cfg: Config, out: Path, metrics: dict[str, Any]) -> None:
    from cov2pose._files import write_text_atomic
    from cov2pose.engine.inference.evaluation import render_report

    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    stage = cfg.demo.second_stage
    report = render_report(metrics) + second_stage_report(metrics)
    resumed = " (resumed: `--resume`)" if metrics["two_stage"].get("resumed") else ""
    report += f"\n## `cov2pose {COMMAND}` run{resumed}\n\n"
    report += "\n".join(f"- {k}: {v:.1f} s" for k, v in metrics["timing_s"].items()) + "\n"
    report += (
        f"\nSettings: `{metrics['two_stage']['config']}` with overrides {metrics['two_stage']['overrides']} "
        f"on {cfg.data.root} (train splits {', '.join(cfg.data.train_splits)}, test split "
        f"{cfg.data.test_split}); first stage: backbone {cfg.model.backbone} at {cfg.model.input_size[1]}x"
        f"{cfg.model.input_size[0]}, head {cfg.model.head}, {cfg.trainer.max_epochs} epochs; second stage: "
        f"crops of {stage.size} px, overrides {list(stage.overrides)}.\n"
    )
    write_text_atomic(out / "report.md", report)


def run_second_stage(
    cfg: Config, out: Path, config_name: str, overrides: Sequence[str], progress: bool
) -> dict[str, Any]:
    """Crop, train and evaluate a second model per object from the first stage's poses (``out/``
    FIRST_RESULTS); write its poses in the source images to ``out/results.csv``.

    ``config_name`` and ``overrides``: the first stage's config and its overrides, which the second model's
    training starts from (then ``demo.second_stage.overrides``, then its data, input size and folders).
    An object's crops of an earlier run (``cov2pose two-stage --resume``) are kept if they were made with the
    same settings around the same boxes; with ``trainer.resume=auto`` its model trains on from its last epoch.
    Returns ``{"per_object" (scores on the crops), "boxes", "crop", "timing_s"}``: metrics.json's
    ``"second_stage"``."""
    from cov2pose._files import write_text_atomic
    from cov2pose.data.detections import detections_from_poses
    from cov2pose.data.results import read_results_csv, write_results_csv
    from cov2pose.engine.training.datamodule import check_data_root

    stage, root, data = cfg.demo.second_stage, out / FOLDER, check_data_root(cfg.data.root)
    root.mkdir(parents=True, exist_ok=True)
    boxes = root / "boxes.json"
    first = read_results_csv(out / FIRST_RESULTS)
    entries = detections_from_poses(data, cfg.data.test_split, first)
    write_text_atomic(boxes, json.dumps(entries, indent=1) + "\n")
    per_object, rows, timing = {}, [], {}
    for obj_id in cfg.data.objects:
        tic = time.perf_counter()
        scores, uncropped = _second_model(cfg, data, root, obj_id, boxes, (config_name, overrides), progress)
        timing[f"second stage obj {obj_id}"] = round(time.perf_counter() - tic, 1)
        per_object[str(obj_id)] = scores
        rows += [] if uncropped is None else read_results_csv(uncropped)
    write_results_csv(out / "results.csv", rows)
    return {
        "per_object": per_object,
        "boxes": f"the first stage's estimates ({FIRST_RESULTS}) projected: {len(entries)} boxes for "
        f"{len(first)} estimates",
        "crop": stage.to_dict(),
        "timing_s": timing,
    }


def two_stage_metrics(
    cfg: Config, out: Path, first: dict[str, Any], second: dict[str, Any]
) -> dict[str, Any]:
    """metrics.json of both stages: the second stage's poses (``out/results.csv``) scored on the source
    images as ``mean`` / ``per_object``, the first stage's scores as ``first_stage``, ``second`` (what
    :func:`run_second_stage` returned) as ``second_stage``."""
    from cov2pose.engine.inference.scoring import score_results
    from cov2pose.engine.training.datamodule import check_data_root

    final = score_results(
        out / "results.csv", check_data_root(cfg.data.root), cfg.data.test_split, cfg.data.objects
    )
    scored = ("mean", "per_object", "ar_targets", "vsd_unavailable")
    metrics = {k: v for k, v in first.items() if k not in scored}
    metrics.update({k: final[k] for k in scored if k in final})
    metrics["first_stage"] = {**{k: first[k] for k in scored if k in first}, "results": FIRST_RESULTS}
    metrics["second_stage"] = second
    return metrics


def _second_model(
    cfg: Config,
    data: Path,
    root: Path,
    obj_id: int,
    boxes: Path,
    first_config: tuple[str, Sequence[str]],
    progress: bool,
) -> tuple[dict[str, Any], Path | None]:
    """Crop, train, evaluate and map back one object's second model: (its scores, the uncropped CSV); an
    object none of whose test targets the first stage boxed scores 0 without a second model (None)."""
    from cov2pose.data.object_crop import CROP_INFO, CropSpec, crop_dataset, crops_made_with, uncrop_results
    from cov2pose.engine.config import load_config
    from cov2pose.engine.inference.evaluation import MISSED_KEY, evaluate
    from cov2pose.engine.training.run import TrainingFailed, train

    stage, folder = cfg.demo.second_stage, root / f"obj_{obj_id:06d}"
    crops, run, ev = folder / "crops", folder / "run", folder / "eval"
    spec = CropSpec(size=stage.size, box_scale=stage.box_scale, jitter=stage.jitter, seed=cfg.seed)
    splits = [*cfg.data.train_splits, cfg.data.test_split]
    if not crops_made_with(crops, data, splits, [obj_id], spec, boxes):  # else kept by --resume
        shutil.rmtree(crops, ignore_errors=True)  # crops this command made with other settings or boxes
        crop_dataset(data, crops, splits, [obj_id], spec, progress, boxes)
    if not (crops / "test_targets_bop19.json").is_file():  # the first stage boxed none of its targets
        missed = json.loads((crops / CROP_INFO).read_text(encoding="utf-8"))["targets_without_detection"]
        return {"add(-s)": 0.0, "count": 0, MISSED_KEY: len(missed.get(cfg.data.test_split, []))}, None
    config_name, overrides = first_config  # the first stage's config and overrides
    stage_cfg = load_config(
        config_name,
        [
            *overrides,
            *stage.overrides,
            f"data.root={crops}",
            f"data.objects=[{obj_id}]",
            f"model.input_size=[{stage.size},{stage.size}]",
            f"trainer.out_dir={run}",
            f"trainer.progress_bar={str(progress).lower()}",
            "data.cache_dir=null",
        ],
    )
    (result,) = train(stage_cfg)
    if result.status != "finished":
        raise TrainingFailed(result.message)
    metrics = evaluate(run, crops, ev, split=cfg.data.test_split, progress=progress)
    uncropped = ev / "results_uncropped.csv"
    uncrop_results(ev / "results.csv", crops, uncropped, split=cfg.data.test_split)
    return metrics["per_object"][str(obj_id)], uncropped


_COLUMNS = (("add(-s)", 1), ("rotation_error_deg_mean", 2), ("translation_error_mm_mean", 2), ("ar", 1))


def _cell(scores: dict[str, Any], key: str, digits: int) -> str:
    return f"{scores[key]:.{digits}f}" if key in scores else "-"


def second_stage_report(metrics: dict[str, Any]) -> str:
    """The report's section: each object's ADD(-S) after the first stage and after both (the tables above:
    both), with the second's errors, AR and the targets the first stage's boxes missed."""
    from cov2pose.engine.inference.evaluation import MISSED_KEY

    first, second = metrics["first_stage"], metrics["second_stage"]
    lines = [
        "\n## Two stages: crops around the first stage's estimates\n",
        "The tables above score the second stage's poses in the source images (`results.csv`); the first "
        f"(whole-image) stage's are in `{first['results']}`, its pictures in `vis/`. Test boxes: "
        f"{second['boxes']}; training boxes: bbox_visib (ground truth), centres jittered by up to "
        f"{second['crop']['jitter']} of the box; crops of {second['crop']['size']} px.\n",
        "| object | ADD(-S) first | ADD(-S) both | rot. mean (deg) | trans. mean (mm) | AR | missed |",
        "|---|---|---|---|---|---|---|",
    ]
    for obj, scores in metrics["per_object"].items():
        before = first["per_object"].get(obj, {}).get("add(-s)", float("nan"))
        cells = [_cell(scores, key, digits) for key, digits in _COLUMNS]
        lines.append(f"| {obj} | {before:.1f} | {' | '.join(cells)} | {scores.get(MISSED_KEY, 0)} |")
    mean = metrics["mean"]
    lines.append(f"| mean | {first['mean']['add(-s)']:.1f} | {mean['add(-s)']:.1f} | | | | |")
    return "\n".join(lines) + "\n"
