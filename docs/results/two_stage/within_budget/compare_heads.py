"""The SPD head against the GAP + MLP control in the shipped two-stage benchmark (docs/RECIPE.md, section 7b):
the per-object scores that `summarise.py` wrote for each head's runs, side by side.

    python docs/results/two_stage/within_budget/compare_heads.py SPD_DIR GAP_DIR OUT

SPD_DIR / GAP_DIR: folders `summarise.py` wrote for each head's runs (their scored_stage{1,2}.json, read as
written). Writes OUT/heads.md (the objects both folders scored, the mean when both scored all the same ones)
and OUT/heads.png.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HEADS = ("SPD head", "GAP + MLP")


def scores(folder: Path) -> dict[int, dict]:
    return {s: json.loads((folder / f"scored_stage{s}.json").read_text()) for s in (1, 2)}


def row(name: str, spd: dict[int, dict], gap: dict[int, dict], obj: str | None) -> str:
    def pick(scored: dict[int, dict], stage: int) -> dict:
        return scored[stage]["mean"] if obj is None else scored[stage]["per_object"][obj]

    cells = [name]
    for stage in (1, 2):
        cells.append(f"{pick(spd, stage)['add(-s)']:.1f} / {pick(gap, stage)['add(-s)']:.1f}")
    s2, g2 = pick(spd, 2), pick(gap, 2)
    cells += [
        f"{s2['rotation_error_deg_mean']:.1f} / {g2['rotation_error_deg_mean']:.1f}",
        f"{s2['translation_error_mm_mean']:.1f} / {g2['translation_error_mm_mean']:.1f}",
        f"{s2['ar']:.1f} / {g2['ar']:.1f}",
        f"{g2['add(-s)'] - s2['add(-s)']:+.1f}",
    ]
    return "| " + " | ".join(cells) + " |"


def main(spd_dir: Path, gap_dir: Path, out: Path) -> None:
    spd, gap = scores(spd_dir), scores(gap_dir)
    objects = [o for o in spd[2]["per_object"] if o in gap[2]["per_object"]]
    lines = [
        "| object | stage 1 ADD(-S) % SPD / GAP | **two stages** ADD(-S) % SPD / GAP | rot ° SPD / GAP | "
        "trans mm SPD / GAP | AR SPD / GAP | GAP - SPD (two stages) |",
        "|---|---|---|---|---|---|---|",
        *(row(o, spd, gap, o) for o in objects),
    ]
    same_objects = len(objects) == len(spd[2]["per_object"]) == len(gap[2]["per_object"])
    if same_objects:  # a mean over different objects is no comparison
        lines.append(row(f"mean of {len(objects)}", spd, gap, None))
    out.mkdir(parents=True, exist_ok=True)
    (out / "heads.md").write_text("\n".join(lines) + "\n")
    plot(spd, gap, objects, same_objects, out / "heads.png")
    print("\n".join(lines))


def plot(spd: dict[int, dict], gap: dict[int, dict], objects: list[str], with_mean: bool, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    x = np.arange(len(objects) + with_mean)
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, (label, scored) in enumerate(zip(HEADS, (spd, gap), strict=True)):
        values = [scored[2]["per_object"][o]["add(-s)"] for o in objects]
        values += [scored[2]["mean"]["add(-s)"]] if with_mean else []
        ax.bar(x + (k - 0.5) * 0.4, values, width=0.4, label=f"{label}, two stages (3 + 4 epochs)")
    ax.axhline(70.0, color="grey", linestyle="--", linewidth=1, label="the goal: 70% mean")
    ax.set_xticks(x, [f"obj {o}" for o in objects] + (["mean"] if with_mean else []))
    ax.set_ylabel("ADD(-S) %")
    ax.set_ylim(0, 100)
    ax.set_title("cov2pose benchmark, the same budget for both heads (seed 0, 2-core CPU)", fontsize=10)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]))
