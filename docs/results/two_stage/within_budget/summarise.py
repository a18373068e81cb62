"""The within-budget two-stage table (docs/RECIPE.md, section 7b): both stages' BOP19 CSVs of one or more
`cov2pose benchmark ... demo.second_stage.enabled=true` runs, scored on the benchmark's test split by
`cov2pose score`'s scorer (ADD(-S), the errors and AR in the source images), with each stage's wall time.

    python docs/results/two_stage/within_budget/summarise.py DATA OUT RUN [RUN ...]

DATA: the benchmark's data folder; RUN: a benchmark output folder (its metrics.json and results CSVs: the
first stage's in results_first_stage.csv and the second's in results.csv, or, as written before
`cov2pose score` existed, results.csv and results_second_stage.csv). Writes OUT/results_stage{1,2}.csv (the
runs' rows together), OUT/scored_stage{1,2}.json, OUT/table.md and OUT/within_budget.png (titled with the
runs' pose head, read from RUN/run/config.yaml).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from cov2pose.data.results import read_results_csv, write_results_csv
from cov2pose.engine.inference.scoring import score_results


def stage_files(run: Path) -> tuple[Path, Path]:
    if (run / "results_first_stage.csv").is_file():
        return run / "results_first_stage.csv", run / "results.csv"
    return run / "results.csv", run / "results_second_stage.csv"


def timings(runs: list[Path]) -> dict[str, dict[str, float]]:
    """Per object: its first stage's training (the run's first object's includes the feature caching),
    the run's first-stage evaluation, its second stage (cropping, caching, training, evaluation)."""
    out = {}
    for run in runs:
        metrics = json.loads((run / "metrics.json").read_text())
        timing, second = metrics["timing_s"], metrics["second_stage"]["timing_s"]
        for key, seconds in timing.items():
            if key.startswith("train obj "):
                obj = key.removeprefix("train obj ")
                out[obj] = {
                    "first": seconds,
                    "evaluate (run)": timing["evaluate"],
                    "second": second[f"second stage obj {obj}"],
                }
    return out


def pose_head(runs: list[Path]) -> str:
    """The runs' ``model.head`` (one for all of them: a table compares objects, not heads)."""
    import yaml

    heads = {yaml.safe_load((run / "run" / "config.yaml").read_text())["model"]["head"] for run in runs}
    if len(heads) != 1:
        sys.exit(f"the runs were trained with different heads {sorted(heads)}: summarise each head apart")
    return heads.pop()


def main(data: Path, out: Path, runs: list[Path]) -> None:
    head = pose_head(runs)  # before the scoring: runs of different heads are refused at once
    out.mkdir(parents=True, exist_ok=True)
    scored, objects = {}, sorted(int(o) for o in timings(runs))
    for stage in (1, 2):
        rows = [row for run in runs for row in read_results_csv(stage_files(run)[stage - 1])]
        write_results_csv(out / f"results_stage{stage}.csv", rows)
        scored[stage] = score_results(out / f"results_stage{stage}.csv", data, objects=objects)
        scored[stage]["results"] = f"results_stage{stage}.csv"
        (out / f"scored_stage{stage}.json").write_text(json.dumps(scored[stage], indent=2) + "\n")
    times = timings(runs)
    lines = [
        "| object | stage 1 (whole image, 3 epochs) | **two stages** (+ crop model, 4 epochs) | "
        "two stages: rot / trans mean | AR stage 1 / two stages | missed | wall time: stage 1 train + stage 2 (min) |",
        "|---|---|---|---|---|---|---|",
    ]
    for obj, second in scored[2]["per_object"].items():
        first, t = scored[1]["per_object"][obj], times[obj]
        lines.append(
            f"| {obj} | {first['add(-s)']:.1f} | **{second['add(-s)']:.1f}** | "
            f"{second['rotation_error_deg_mean']:.1f}° / {second['translation_error_mm_mean']:.1f} mm | "
            f"{first['ar']:.1f} / {second['ar']:.1f} | {second.get('targets_missed', 0)} | "
            f"{t['first'] / 60:.1f} + {t['second'] / 60:.1f} = {(t['first'] + t['second']) / 60:.1f} |"
        )
    mean1, mean2 = scored[1]["mean"], scored[2]["mean"]
    lines.append(
        f"| mean of {len(scored[2]['per_object'])} | {mean1['add(-s)']:.1f} | **{mean2['add(-s)']:.1f}** | | "
        f"{mean1['ar']:.1f} / {mean2['ar']:.1f} (all targets) | | |"
    )
    (out / "table.md").write_text("\n".join(lines) + "\n")
    plot(out, head)
    print("\n".join(lines))


def plot(out: Path, head: str) -> None:
    """OUT/within_budget.png: ADD(-S) per object after the first stage and after both, from the scores."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    scored = {s: json.loads((out / f"scored_stage{s}.json").read_text()) for s in (1, 2)}
    objects = list(scored[2]["per_object"])
    x = np.arange(len(objects) + 1)
    fig, ax = plt.subplots(figsize=(7, 4))
    for offset, stage, label in ((-0.2, 1, "whole image, 3 epochs"), (0.2, 2, "two stages, 3 + 4 epochs")):
        values = [scored[stage]["per_object"][o]["add(-s)"] for o in objects] + [
            scored[stage]["mean"]["add(-s)"]
        ]
        ax.bar(x + offset, values, width=0.4, label=label)
    ax.axhline(70.0, color="grey", linestyle="--", linewidth=1, label="the goal: 70% mean")
    ax.set_xticks(x, [f"obj {o}" for o in objects] + ["mean"])
    ax.set_ylabel("ADD(-S) %")
    ax.set_ylim(0, 100)
    ax.set_title(
        f"cov2pose benchmark within ~30 min per object, {head} head (seed 0, 2-core CPU)", fontsize=10
    )
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    fig.tight_layout()
    fig.savefig(out / "within_budget.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]), [Path(a) for a in sys.argv[3:]])
