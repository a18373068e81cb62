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


Series = tuple[str, str]  # (head, rerun label or ""): one curve of the plot, one block of the table


def series(row: dict) -> Series:
    """The curve a row belongs to: its head and its rerun label (crossover.py --rerun; "" for a first run)."""
    return row["head"], row.get("rerun") or ""


def name(key: Series) -> str:
    head, rerun = key
    return f"{head} (rerun {rerun})" if rerun else head


def label(key: Series) -> str:
    head, rerun = key
    return LABELS.get(head, head) + (f"; second run of seed 0, {rerun}" if rerun else "")


def grouped(rows: list[dict]) -> dict[Series, dict[int, list[dict]]]:
    by = defaultdict(lambda: defaultdict(list))
    for row in rows:
        by[series(row)][row["epochs"]].append(row)
    return by


def plot(rows: list[dict], folder: Path, curve_stages: int) -> None:
    """curve.png of the rows with ``curve_stages`` trainable stages, stages.png once other counts ran."""
    curve = [r for r in rows if r["stages"] == curve_stages]
    if not curve:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_curve(plt, curve, folder)
    text = summary(grouped(curve))
    axis = stages_axis(rows)
    if axis:
        plot_stages(plt, axis, folder)
        text += "\n" + stages_summary(axis)
    (folder / "summary.md").write_text(text)


def plot_curve(plt, rows: list[dict], folder: Path) -> None:
    from matplotlib.ticker import FuncFormatter

    by = grouped(rows)
    colours = {head: f"C{i}" for i, head in enumerate(sorted({r["head"] for r in rows}))}
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.0))
    for ax, (key, title) in zip(axes, METRICS, strict=True):
        for (head, rerun), epochs in sorted(by.items()):
            groups = [epochs[e] for e in sorted(epochs)]
            xs = [statistics.mean(r["samples"] for r in group) for group in groups]
            vals = [[value(r, key) for r in group] for group in groups]
            colour, style = colours[head], "--" if rerun else "-"
            means = [statistics.mean(v) for v in vals]
            ax.plot(xs, means, style, marker="o", color=colour, label=label((head, rerun)))
            ax.fill_between(xs, [min(v) for v in vals], [max(v) for v in vals], color=colour, alpha=0.15)
            for group, v in zip(groups, vals, strict=True):
                ax.scatter([r["samples"] for r in group], v, s=12, alpha=0.6, color=colour)
        ax.set_xscale("log")
        ax.set_xticks(sorted({row["samples"] for row in rows}))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
        ax.xaxis.set_minor_formatter(FuncFormatter(lambda x, _: ""))
        ax.set_xlabel("training samples seen")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=8)
    fig.suptitle(
        "Benchmark duck (LM-O-like views), Lite0 last 3 stages trained, plateau LR; band: min-max over seeds"
    )
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    fig.savefig(folder / "curve.png", dpi=110)
    plt.close(fig)


def stages_axis(rows: list[dict]) -> list[tuple[int, dict]]:
    """``(stages, row)`` of seed 0 at the largest milestone every measured stage count reached (the
    stages axis compares the counts at one budget)."""
    seed0 = [r for r in rows if r["seed"] == 0 and r.get("rerun") is None]
    reached: dict[int, set[int]] = defaultdict(set)
    for r in seed0:
        reached[r["stages"]].add(r["epochs"])
    if len(reached) < 2:
        return []
    common = set.intersection(*reached.values())
    if not common:
        return []
    budget = max(common)
    axis = []
    for r in seed0:
        if r["epochs"] == budget:
            legs = [q for q in seed0 if (q["head"], q["stages"]) == (r["head"], r["stages"])]
            seconds = sum(q["train_s_this_leg"] for q in legs if q["epochs"] <= budget)
            axis.append((r["stages"], {**r, "train_s_total": seconds}))
    return sorted(axis, key=lambda kr: kr[0])


def plot_stages(plt, axis: list[tuple[int, dict]], folder: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    heads = sorted({r["head"] for _, r in axis})
    for ax, (key, label) in zip(axes, METRICS, strict=True):
        for head in heads:
            points = [(k, value(r, key)) for k, r in axis if r["head"] == head]
            ax.plot(*zip(*points, strict=True), marker="o", label=LABELS.get(head, head))
        ax.set_xticks(sorted({k for k, _ in axis}))
        ax.set_xlabel("trainable backbone stages (the last K of Lite0's 7)")
        ax.set_title(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper left")  # the low-K corner is empty
    epochs, samples = axis[0][1]["epochs"], axis[0][1]["samples"]
    budget = f"{epochs} epochs ({samples / 1000:.0f}k samples) per run"
    fig.suptitle(f"Benchmark duck, seed 0, {budget}, plateau LR")
    fig.tight_layout()
    fig.savefig(folder / "stages.png", dpi=110)
    plt.close(fig)


def stages_summary(axis: list[tuple[int, dict]]) -> str:
    header = "| head | stages | epochs | samples | test ADD(-S) % | rot. deg | trans. mm | train s |"
    lines = [header, "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for k, r in sorted(axis, key=lambda kr: (kr[1]["head"], kr[0])):
        lines.append(
            f"| {r['head']} | {k} | {r['epochs']} | {r['samples']} | {value(r, 'add(-s)'):.1f} "
            f"| {value(r, 'rotation_error_deg_mean'):.1f} | {value(r, 'translation_error_mm_mean'):.1f} "
            f"| {r['train_s_total']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def summary(by) -> str:
    header = (
        "| head | epochs | samples | seeds | test ADD(-S) % (mean ± sd; per seed) | rot. deg | trans. mm |"
    )
    lines = [header, "|---|---:|---:|---:|---|---:|---:|"]
    for key, epochs in sorted(by.items()):
        for e in sorted(epochs):
            group = sorted(epochs[e], key=lambda r: r["seed"])
            adds = [value(r, "add(-s)") for r in group]
            sd = statistics.stdev(adds) if len(adds) > 1 else 0.0
            per_seed = " / ".join(f"{a:.1f}" for a in adds)
            rot = statistics.mean(value(r, "rotation_error_deg_mean") for r in group)
            trans = statistics.mean(value(r, "translation_error_mm_mean") for r in group)
            samples = int(statistics.mean(r["samples"] for r in group))
            lines.append(
                f"| {name(key)} | {e} | {samples} | {len(group)} | {statistics.mean(adds):.1f} ± {sd:.1f} "
                f"({per_seed}) | {rot:.1f} | {trans:.1f} |"
            )
    return "\n".join(lines) + "\n"
