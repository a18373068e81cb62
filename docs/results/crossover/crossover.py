"""Issue 16, section 3: does the SPD head overtake the first-order GAP + MLP head with budget?

Test ADD(-S) and rotation / translation error of the benchmark's duck against training samples seen, for
the SPD head and the GAP + MLP control on the same trainable backbone (the benchmark recipe's last stages
of the ImageNet Lite0, cached frozen prefix), at the paper's plateau schedule so that one run gives the
whole curve: each run trains to the milestone epochs in turn (``trainer.resume=auto``), and its best
validation checkpoint so far is scored on the test split at each milestone. Seed-major: every head and seed
reaches the first milestones before any run goes on (3 seeds at ~40k samples, seed 0 further).

    python docs/results/crossover/crossover.py --out DIR --cache-only   # render, cache the features
    OMP_NUM_THREADS=1 python docs/results/crossover/crossover.py --out DIR --variants spd &
    OMP_NUM_THREADS=1 python docs/results/crossover/crossover.py --out DIR --variants gap_mlp &
    python docs/results/crossover/crossover.py --out DIR --plot-only   # curve.png and summary.md here

The trainable-stages axis: the same runs with ``--stages K`` (the last K backbone stages trained; their own
feature cache, so ``--cache-only --stages K`` first), plotted against K at the first milestones' budget.

``--rerun LABEL`` repeats runs whose rows the record already holds (its runs' folders gone): the new rows
carry the label and are their own series in the plot and the table, beside the first runs'.

Resumable: a milestone with a row in DIR/curve.jsonl is not run again; an interrupted run continues from
its last completed epoch. The rows are copied to --record (docs/results/crossover/curve.jsonl) as they come.
A row's ``train_s_this_leg`` is the wall time of training from the previous milestone to this one: of a leg
cut by a stop and resumed, the cut attempt's time to its last completed epoch, which the checkpoints keep
(before they did: DIR/cut_legs.jsonl), plus the resumed attempt's; ``train_s_of_cut_attempts`` the former.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
BASE = [  # the benchmark's views and recipe, the duck alone, the paper's plateau schedule
    "synth.objects=[duck]",
    "data.objects=[1]",
    "synth.n_test=300",
    "optim.schedule=plateau",
    "loss.translation_weight=1",  # eq. 10 as the curves were measured (the benchmark ships 3 since then)
    "trainer.log_every_n_steps=50",
    "trainer.progress_bar=false",  # one line per epoch in the log of a long unattended run
]


# the curves: a head with its own settings. The SPD head at the Stiefel step the demo's seed study chose
# (docs/RECIPE.md section 6: at the benchmark's 1e-2 the random spatial frame hardly moves), and at 1e-2
VARIANTS = {
    "spd": ["model.head=spd", "optim.stiefel_lr=0.1"],
    "spd_stiefel1e-2": ["model.head=spd", "optim.stiefel_lr=0.01"],
    "gap_mlp": ["model.head=gap_mlp"],
}


@functools.cache
def benchmark_stages() -> int:
    """The benchmark recipe's trainable stages: the curves' stage count (their runs keep plain names)."""
    from cov2pose.engine.config import load_config

    return load_config("benchmark").model.trainable_stages


def run_name(variant: str, seed: int, stages: int) -> str:
    return f"{variant}_seed{seed}" if stages == benchmark_stages() else f"{variant}_k{stages}_seed{seed}"


def config(out: Path, variant: str, seed: int, epochs: int, extra: list[str], stages: int):
    from cov2pose.engine.config import load_config

    return load_config(
        "benchmark",
        [
            *BASE,
            f"seed={seed}",
            *VARIANTS[variant],
            f"model.trainable_stages={stages}",
            f"trainer.max_epochs={epochs}",
            f"trainer.out_dir={out / run_name(variant, seed, stages)}",
            f"data.root={out / 'data'}",
            f"data.cache_dir={out / 'feature_cache'}",
            "trainer.resume=auto",
            *extra,
        ],
    )


# the meter's key in the checkpoints: the one its first version, a counter of samples alone, had, so that
# the runs' existing checkpoints restore into it
METER_STATE_KEY = "samples_counter.<locals>.SamplesSeen"


def leg_meter(key: list):
    """A callback that meters a run's training samples and the wall seconds of its leg ``key`` (from the
    meter's creation, just before training). Both are kept in every checkpoint the run saves, so a resumed
    run counts on, and a leg whose attempt was cut — a SIGTERM or a SIGKILL alike — counts the attempt's time
    up to the checkpoint its resume continues from; the steps after it are done again, and not counted."""
    import lightning.pytorch as pl

    leg = json.dumps(key)

    class LegMeter(pl.Callback):
        def __init__(self):
            self.samples = 0
            self.seconds_before = 0.0  # this leg's earlier attempts, to the checkpoint resumed from
            self.start = time.perf_counter()

        @property
        def state_key(self) -> str:
            return METER_STATE_KEY

        def leg_seconds(self) -> float:
            return self.seconds_before + time.perf_counter() - self.start

        def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
            self.samples += len(batch["R"])

        def state_dict(self):
            return {"samples": self.samples, "leg": leg, "leg_seconds": self.leg_seconds()}

        def load_state_dict(self, state):
            self.samples = int(state["samples"])
            if state.get("leg") == leg:  # an earlier leg's checkpoint, or one of before the time was kept: 0
                self.seconds_before = float(state["leg_seconds"])

    return LegMeter()


def cut_legs_seconds(out: Path, key: list) -> float:
    """The kept seconds of the leg ``key``'s attempts cut before the checkpoints kept the leg's time, as
    recorded in DIR/cut_legs.jsonl (by the driver's earlier version on a SIGTERM, or by hand from their epoch
    log lines); the driver no longer writes there, since the checkpoints keep that time."""
    return sum(r["train_s_kept"] for r in read_rows(out / "cut_legs.jsonl") if r["key"] == key)


def milestone(
    out: Path, variant: str, seed: int, epochs: int, extra: list[str], stages: int, rerun: str | None
) -> dict:
    from cov2pose.engine.inference.evaluation import evaluate
    from cov2pose.engine.training.run import train

    cfg = config(out, variant, seed, epochs, extra, stages)
    key = [variant, seed, stages, epochs, rerun]
    meter = leg_meter(key)
    results = train(cfg, callbacks=[meter])
    if results[0].status != "finished":  # a stop: the checkpoint resumed from holds the time kept
        raise RuntimeError(f"{variant} seed {seed} epoch {epochs}: {results[0].message}")
    recorded_cut_s = cut_legs_seconds(out, key)
    train_s, cut_s = meter.leg_seconds() + recorded_cut_s, meter.seconds_before + recorded_cut_s
    run_dir = Path(cfg.trainer.out_dir)
    metrics = evaluate(
        run_dir,
        out / "data",
        out / "eval" / f"{run_name(variant, seed, stages)}_epoch{epochs}",
        num_vis=0,
        progress=False,
        metrics="add",
    )
    keep = ("add(-s)", "rotation_error_deg_mean", "rotation_error_deg_median")
    keep += ("translation_error_mm_mean", "translation_error_mm_median", "count")
    obj = {key: metrics["per_object"]["1"][key] for key in keep}
    return {
        "head": variant,
        "settings": VARIANTS[variant] + extra,
        "seed": seed,
        "stages": stages,
        "epochs": epochs,
        "samples": meter.samples,
        "train_s_this_leg": round(train_s, 1),
        **({"train_s_of_cut_attempts": round(cut_s, 1)} if cut_s else {}),
        "metrics": obj,
    }


def read_rows(path: Path) -> list[dict]:
    return (
        [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []
    )


def run(args) -> None:
    from cov2pose.engine.studies.demo import synthesise_once

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    cfg = config(out, args.variants[0], 0, 1, args.override, args.stages)
    synthesise_once(cfg, out / "data", progress=False)  # one dataset for every run (seed 0's images)
    if args.cache_only:  # the frozen prefix's features, once, before parallel runs share them
        from cov2pose.engine.training.run import build_datamodule, build_network

        model, split = build_network(cfg)
        build_datamodule(cfg, 1, model, split).prepare_data()
        return
    plan = [(epochs, seed) for epochs in args.milestones[: args.first] for seed in args.seeds]
    plan += [(epochs, args.seeds[0]) for epochs in args.milestones[args.first :]]
    for epochs, seed in plan:
        for variant in args.variants:
            rows = read_rows(out / "curve.jsonl")
            done = {(r["head"], r["seed"], r["stages"], r["epochs"], r.get("rerun")) for r in rows}
            if (variant, seed, args.stages, epochs, args.rerun) in done:
                continue
            row = milestone(out, variant, seed, epochs, args.override, args.stages, args.rerun)
            if args.rerun is not None:
                row["rerun"] = args.rerun
            print(json.dumps(row), flush=True)
            for path in (out / "curve.jsonl", args.record):
                with open(path, "a") as f:
                    f.write(json.dumps(row) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--variants", nargs="+", default=["spd", "gap_mlp"], choices=list(VARIANTS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--milestones", type=int, nargs="+", default=[1, 2, 4, 8, 16, 28])
    parser.add_argument(
        "--first", type=int, default=3, help="milestones every seed reaches (the rest: seed 0)"
    )
    parser.add_argument(
        "--stages",
        type=int,
        default=None,
        help="trainable backbone stages (the stages axis; default: the benchmark recipe's, the curves')",
    )
    parser.add_argument(
        "--rerun",
        metavar="LABEL",
        default=None,
        help="these runs repeat runs already in --record (e.g. on a fresh machine): their rows carry LABEL "
        "(e.g. the date) and are plotted and tabled as their own series",
    )
    parser.add_argument("--plot-only", action="store_true")
    parser.add_argument("--cache-only", action="store_true", help="render and cache the features, then stop")
    parser.add_argument(
        "--record",
        type=Path,
        default=HERE / "curve.jsonl",
        help="the committed copy of the rows (plots beside)",
    )
    parser.add_argument("override", nargs="*", help="KEY=VALUE overrides of every run")
    args = parser.parse_args()
    if args.stages is None:
        args.stages = benchmark_stages()
    if not args.plot_only:
        run(args)
    sys.path.insert(0, str(HERE))
    from plot_crossover import plot

    plot(read_rows(args.record), args.record.parent, benchmark_stages())


if __name__ == "__main__":
    main()
