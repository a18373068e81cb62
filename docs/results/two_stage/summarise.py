"""Collect run.sh's outputs into this folder: table.md, two_stage.png and each object's files.

    python docs/results/two_stage/summarise.py DATA OUT docs/results/two_stage

DATA: the benchmark's data folder (for the boxes' offsets from the ground truth's); OUT: run.sh's folder.
An object whose run has not finished is left out of the table (and said so).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

from cov2pose.data.bop_io import load_json

ROUND4 = Path(__file__).resolve().parent.parent / "benchmark_round4"
NAMES = {1: "duck", 2: "cup", 3: "bunny_plain", 4: "printed_box"}


def whole_image_metrics(obj_id: int) -> dict:
    """The first stage's scores (the whole-image model whose estimates gave the boxes)."""
    path = ROUND4 / "levers" / "metrics_tw3.json" if obj_id == 1 else ROUND4 / f"metrics_obj{obj_id:06d}.json"
    return json.loads(path.read_text())["per_object"][str(obj_id)]


def box_offsets(data: Path, boxes: Path, obj_id: int) -> np.ndarray:
    """Each box's centre offset from its target's bbox_visib centre, over the larger side of bbox_visib."""
    truth = {}
    for scene in sorted((data / "test").iterdir()):
        info = load_json(scene / "scene_gt_info.json", "scene_gt_info")
        gt = load_json(scene / "scene_gt.json", "scene_gt")
        for im_id, entries in info.items():
            for entry, inst in zip(entries, gt[im_id], strict=True):
                if inst["obj_id"] == obj_id:
                    truth[(int(scene.name), int(im_id))] = entry["bbox_visib"]

    def centre(box):
        return np.array([box[0] + box[2] / 2, box[1] + box[3] / 2])

    offsets = []
    for e in json.loads(boxes.read_text()):
        box = truth[(e["scene_id"], e["image_id"])]
        offsets.append(np.linalg.norm(centre(e["bbox"]) - centre(box)) / max(box[2], box[3]))
    return np.array(offsets)


def collect(data: Path, out: Path, dest: Path, obj_id: int) -> dict | None:
    run = out / f"obj{obj_id}"
    if not all((run / f"eval_{t}" / "error_split.txt").is_file() for t in ("crops", "crops_det")):
        return None
    row = {"object": f"{obj_id} {NAMES[obj_id]}", "whole": whole_image_metrics(obj_id)}
    for kind, folder in (("det", "crops_det"), ("gt", "crops")):
        ev = run / f"eval_{folder}"
        metrics = json.loads((ev / "metrics.json").read_text())
        row[kind] = metrics["per_object"][str(obj_id)]
        row[f"{kind}_split"] = json.loads((ev / "error_split.txt").read_text())[str(obj_id)]
        shutil.copy(ev / "metrics.json", dest / f"metrics_obj{obj_id}_{kind}.json")
        shutil.copy(ev / "results_uncropped.csv", dest / f"results_obj{obj_id}_{kind}.csv")
    offsets = box_offsets(data, run / "boxes.json", obj_id)
    row["offset_median"], row["offset_p90"] = float(np.median(offsets)), float(np.percentile(offsets, 90))
    logs = sorted((run / "run" / f"obj_{obj_id:06d}" / "logs" / "csv").glob("version_*/metrics.csv"))
    for i, log in enumerate(logs):
        shutil.copy(log, dest / f"training_log_obj{obj_id}{'' if i == 0 else f'_v{i}'}.csv")
    shutil.copy(run / "boxes.json", dest / f"boxes_obj{obj_id}.json")
    return row


def duck_without_jitter(data: Path, here: Path) -> dict:
    """The duck's row from the crop model of docs/results/crop_duck (trained without jitter) on the boxes
    of the shipped whole-image model (duck_no_jitter/): the duck's jittered run was not made."""
    crop, ours = here.parent / "crop_duck", here / "duck_no_jitter"
    offsets = box_offsets(data, ours / "boxes_from_tw3.json", 1)

    def scores(path: Path) -> dict:
        return json.loads(path.read_text())["per_object"]["1"]

    def split(path: Path) -> dict:
        return json.loads(path.read_text())["1"]

    return {
        "object": "1 duck (crop model without jitter)",
        "whole": whole_image_metrics(1),
        "det": scores(ours / "metrics_spd_crop_on_tw3_boxes.json"),
        "gt": scores(crop / "metrics_spd.json"),
        "det_split": split(ours / "error_split_spd_crop_on_tw3_boxes.json"),
        "gt_split": split(crop / "error_split_spd.json"),
        "offset_median": float(np.median(offsets)),
        "offset_p90": float(np.percentile(offsets, 90)),
    }


def table(rows: list[dict]) -> str:
    head = (
        "| object | whole image (stage 1) | **two stages** (crop on stage-1 boxes) "
        "| crop on GT boxes (bound) | two stages: rot / trans mean | AR two stages | box offset median / p90 "
        "| two stages: rot-only / "
        "trans-only / xy-only / depth-only |\n|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        w, d, g, s = r["whole"], r["det"], r["gt"], r["det_split"]
        lines.append(
            f"| {r['object']} | {w['add(-s)']:.1f} | **{d['add(-s)']:.1f}** | {g['add(-s)']:.1f} | "
            f"{d['rotation_error_deg_mean']:.1f}° / {d['translation_error_mm_mean']:.1f} mm | "
            f"{d['ar']:.1f} | "
            f"{r['offset_median']:.3f} / {r['offset_p90']:.3f} | {s['rotation only']:.1f} / "
            f"{s['translation only']:.1f} / {s['x, y only']:.1f} / {s['depth only']:.1f} |"
        )
    if rows:
        means = [np.mean([r[k]["add(-s)"] for r in rows]) for k in ("whole", "det", "gt")]
        lines.append(
            f"| mean of {len(rows)} | {means[0]:.1f} | **{means[1]:.1f}** | {means[2]:.1f} | | | | |"
        )
    return head + "\n".join(lines) + "\n"


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    x = np.arange(len(rows))
    for i, (kind, label) in enumerate(
        (("whole", "whole image"), ("det", "two stages"), ("gt", "crop, GT boxes (bound)"))
    ):
        ax.bar(x + (i - 1) * 0.27, [r[kind]["add(-s)"] for r in rows], 0.27, label=label)
    ax.axhline(70, color="k", lw=0.8, ls="--")
    ax.set_xticks(x, [r["object"].replace("(crop model without jitter)", "(no jitter)") for r in rows])
    ax.set_ylabel("test ADD(-S) %")
    ax.set_ylim(0, 105)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=8)
    ax.set_title("benchmark, SPD head, seed 0, 8 + 8 epochs (2-core CPU)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str]) -> int:
    data, out, dest = (Path(a) for a in argv)
    rows = []
    for obj_id in (1, 2, 3, 4):
        row = collect(data, out, dest, obj_id)
        if row is None and obj_id == 1:
            row = duck_without_jitter(data, Path(__file__).resolve().parent)
        if row is None:
            print(f"object {obj_id}: not finished, left out")
        else:
            rows.append(row)
    (dest / "table.md").write_text(table(rows))
    plot(rows, dest / "two_stage.png")
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
