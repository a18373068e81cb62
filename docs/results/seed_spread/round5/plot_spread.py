"""spread.png: test ADD(-S) of every run of round 5's seed-spread study, one column per variant.

python docs/results/seed_spread/round5/plot_spread.py   # reads per_seed.json next to it
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

HERE = Path(__file__).parent


def main() -> None:
    table = json.loads((HERE / "per_seed.json").read_text())

    def mean(name: str) -> float:
        return sum(r["add(-s)"] for r in table[name].values()) / len(table[name])

    names = sorted(table, key=mean, reverse=True)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for x, name in enumerate(names):
        for seed, run in table[name].items():
            ax.scatter(x, run["add(-s)"], color="C0", zorder=3)
            ax.annotate(seed[4:], (x, run["add(-s)"]), xytext=(4, -3), textcoords="offset points", fontsize=7)
        ax.hlines(mean(name), x - 0.3, x + 0.3, color="C1")
    ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("test ADD(-S) %  (demo views, 171 steps)")
    ax.set_title("Seed spread of the SPD head: one dot per run (label: data seed), bar: mean")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(HERE / "spread.png", dpi=120)


if __name__ == "__main__":
    main()
