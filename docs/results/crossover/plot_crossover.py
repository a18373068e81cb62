"""curve.png and summary.md of the crossover study from its rows (see crossover.py)."""

from __future__ import annotations

import statistics
from collections import defaultdict
from pathlib import Path

LABELS = {
    "spd": "SPD head (spatial covariance, BiMap/ReEig), Stiefel lr 1e-1",
    "spd_stiefel1e-2": "SPD head, Stiefel lr 1e-2 (the benchmark's)",
    "gap_mlp": "GAP + MLP (first-order control)",
}
METRICS = [
    ("add(-s)", "test ADD(-S) (%)"),
    ("rotation_error_deg_mean", "rotation error (deg, mean)"),
    ("translation_error_mm_mean", "translation error (mm, mean)"),
]


def value(row: dict, key: str) -> float:
    return float(row["metrics"][key])


def grouped(rows: list[dict]) -> dict[str, dict[int, list[dict]]]:
    by = defaultdict(lambda: defaultdict(list))
    for row in rows:
        by[row["head"]][row["epochs"]].append(row)
    return by


def plot(rows: list[dict], folder: Path) -> None:
    if not rows:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    by = grouped(rows)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, (key, label) in zip(axes, METRICS, strict=True):
        for head, epochs in sorted(by.items()):
            groups = [epochs[e] for e in sorted(epochs)]
            xs = [statistics.mean(r["samples"] for r in group) for group in groups]
            vals = [[value(r, key) for r in group] for group in groups]
            line = ax.plot(xs, [statistics.mean(v) for v in vals], marker="o", label=LABELS.get(head, head))[
                0
            ]
            colour = line.get_color()
            ax.fill_between(xs, [min(v) for v in vals], [max(v) for v in vals], color=colour, alpha=0.15)
            for group, v in zip(groups, vals, strict=True):
                ax.scatter([r["samples"] for r in group], v, s=12, alpha=0.6, color=colour)
        ax.set_xscale("log")
        ax.set_xticks(sorted({row["samples"] for row in rows}))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
        ax.xaxis.set_minor_formatter(FuncFormatter(lambda x, _: ""))
        ax.set_xlabel("training samples seen")
        ax.set_title(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(
        "Benchmark duck (LM-O-like views), Lite0 last 3 stages trained, plateau LR; band: min-max over seeds"
    )
    fig.tight_layout()
    fig.savefig(folder / "curve.png", dpi=110)
    plt.close(fig)
    (folder / "summary.md").write_text(summary(by))


def summary(by) -> str:
    header = (
        "| head | epochs | samples | seeds | test ADD(-S) % (mean ± sd; per seed) | rot. deg | trans. mm |"
    )
    lines = [header, "|---|---:|---:|---:|---|---:|---:|"]
    for head, epochs in sorted(by.items()):
        for e in sorted(epochs):
            group = sorted(epochs[e], key=lambda r: r["seed"])
            adds = [value(r, "add(-s)") for r in group]
            sd = statistics.stdev(adds) if len(adds) > 1 else 0.0
            per_seed = " / ".join(f"{a:.1f}" for a in adds)
            rot = statistics.mean(value(r, "rotation_error_deg_mean") for r in group)
            trans = statistics.mean(value(r, "translation_error_mm_mean") for r in group)
            samples = int(statistics.mean(r["samples"] for r in group))
            lines.append(
                f"| {head} | {e} | {samples} | {len(group)} | {statistics.mean(adds):.1f} ± {sd:.1f} "
                f"({per_seed}) | {rot:.1f} | {trans:.1f} |"
            )
    return "\n".join(lines) + "\n"
