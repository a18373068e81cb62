"""Per-seed table of every finished run of the seed-spread study (issue 16 section 2).

    PYTHONPATH=src python docs/results/seed_spread/summarise.py /tmp/ss/study docs/results/seed_spread \
        [VARIANT ...]   # variants to pool into one more row (e.g. the same recipe over other head frames)

Reads OUT/runs/VARIANT/seedS/metrics.json (written by run_variants.py) and writes per_seed.json and
per_seed.md: ADD(-S), mean rotation and translation error per seed, mean and standard deviation (ddof 1),
and the run's largest total gradient norm before clipping (``train/grad_norm_max`` of its training log, where
the trainer logged it).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from cov2pose.viz import read_resumed_metrics_csvs

KEYS = (
    ("add(-s)", "ADD(-S) %"),
    ("rotation_error_deg_mean", "rot ° mean"),
    ("translation_error_mm_mean", "trans mm mean"),
)


def collect(study: Path) -> dict:
    table = {}
    for variant in sorted(p for p in (study / "runs").iterdir() if p.is_dir()):
        runs = {}
        for seed_dir in sorted(variant.glob("seed*")):
            metrics_file = seed_dir / "metrics.json"
            if metrics_file.is_file():
                m = json.loads(metrics_file.read_text())
                runs[seed_dir.name] = {key: round(m["mean"][key], 2) for key, _ in KEYS}
                runs[seed_dir.name]["train_s"] = m.get("train_s")
                runs[seed_dir.name]["grad_norm_max"] = largest_gradient_norm(seed_dir)
        if runs:
            table[variant.name] = runs
    return table


def largest_gradient_norm(run: Path) -> float | None:
    logs = sorted(run.glob("obj_*/logs/csv/version_*/metrics.csv"), key=lambda p: int(p.parent.name[8:]))
    points = read_resumed_metrics_csvs(logs).get("train/grad_norm_max", []) if logs else []
    return round(max(value for _, value in points), 1) if points else None


def stats(values: list[float]) -> str:
    a = np.asarray(values, dtype=float)
    return f"{a.mean():.1f} ± {a.std(ddof=1):.1f}" if len(a) > 1 else f"{a.mean():.1f}"


def render(table: dict) -> str:
    lines = [
        "| variant | seed | " + " | ".join(label for _, label in KEYS) + " | train s | max grad norm |",
        "|---" * 7 + "|",
    ]
    for variant, runs in table.items():
        for seed, r in runs.items():
            lines.append(
                f"| {variant} | {seed[4:]} | "
                + " | ".join(str(r[k]) for k, _ in KEYS)
                + f" | {r['train_s']} | {r.get('grad_norm_max') or ''} |"
            )
        cells = [stats([r[k] for r in runs.values()]) for k, _ in KEYS]
        lines.append(f"| **{variant}** | mean ± std | " + " | ".join(cells) + " | | |")
    return "\n".join(lines) + "\n"


def pooled_row(table: dict, names: list[str]) -> str:
    runs = [r for name in names for r in table.get(name, {}).values()]
    cells = [stats([r[k] for r in runs]) for k, _ in KEYS]
    return f"| **pooled: {' + '.join(names)}** | {len(runs)} runs | " + " | ".join(cells) + " | | |\n"


if __name__ == "__main__":
    study, dest, pool = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:]
    table = collect(study)
    text = render(table) + (pooled_row(table, pool) if pool else "")
    (dest / "per_seed.json").write_text(json.dumps(table, indent=2) + "\n")
    (dest / "per_seed.md").write_text(text)
    print(text)
