"""docs/results/crossover/crossover.py at a tiny size: the curve's rows, samples counted across resumed
legs, a rerun that trains nothing, the plot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "results" / "crossover" / "crossover.py"
TINY = [
    "synth.n_train=30",
    "synth.n_test=6",
    "synth.workers=1",
    "trainer.batch_size=8",
    "data.eval_points=100",
    "synth.write_depth=false",
]


def _run(out: Path, record: Path, *plan: str) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), "--out", str(out), "--record", str(record), "--variants", "spd"]
    plan = plan or ("--seeds", "0", "1", "--milestones", "1", "2", "--first", "1")  # a one-value option last
    return subprocess.run([*command, "gap_mlp", *plan, *TINY], capture_output=True, text=True, timeout=900)


def test_the_crossover_driver_makes_resumable_curves(tmp_path):
    record = tmp_path / "committed" / "curve.jsonl"
    record.parent.mkdir()
    done = _run(tmp_path / "study", record)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = [json.loads(line) for line in record.read_text().splitlines()]
    keys = sorted((r["head"], r["seed"], r["epochs"]) for r in rows)
    assert keys == sorted(
        [(h, s, 1) for h in ("spd", "gap_mlp") for s in (0, 1)] + [(h, 0, 2) for h in ("spd", "gap_mlp")]
    )
    by = {(r["head"], r["seed"], r["epochs"]): r for r in rows}
    for head in ("spd", "gap_mlp"):
        one, two = by[head, 0, 1]["samples"], by[head, 0, 2]["samples"]
        assert one > 0 and two == 2 * one  # the second leg resumes the first and counts on
        assert 0.0 <= by[head, 0, 2]["metrics"]["add(-s)"] <= 100.0
    assert (record.parent / "curve.png").stat().st_size > 0
    assert "| spd | 1 |" in (record.parent / "summary.md").read_text()
    again = _run(tmp_path / "study", record)
    assert again.returncode == 0, again.stderr[-3000:]
    assert len(record.read_text().splitlines()) == len(rows)  # nothing trained or recorded twice

    # the stages axis: the same heads with one more trainable stage, in their own runs, at the budget
    # every stage count reached (epoch 1 here)
    deeper = _run(tmp_path / "study", record, "--seeds", "0", "--milestones", "1", "--stages", "4")
    assert deeper.returncode == 0, deeper.stderr[-3000:]
    rows = [json.loads(line) for line in record.read_text().splitlines()]
    assert sorted((r["head"], r["stages"]) for r in rows if r["stages"] == 4) == [("gap_mlp", 4), ("spd", 4)]
    assert (tmp_path / "study" / "spd_k4_seed0").is_dir()
    assert (record.parent / "stages.png").stat().st_size > 0
    table = (record.parent / "summary.md").read_text()
    assert "| spd | 4 | 1 |" in table and "| spd | 3 | 1 |" in table


def test_a_rerun_is_its_own_series_and_stays_off_the_stages_axis(tmp_path):
    """Rows of ``crossover.py --rerun LABEL`` (the same head and seed measured again) are neither pooled
    with the first run's as if they were other seeds nor counted twice on the stages axis."""
    sys.path.insert(0, str(SCRIPT.parent))
    from plot_crossover import grouped, plot, stages_axis, summary

    def row(epochs: int, add: float, stages: int = 3, **extra) -> dict:
        metrics = {"add(-s)": add, "rotation_error_deg_mean": 10.0, "translation_error_mm_mean": 5.0}
        return {"head": "spd", "seed": 0, "stages": stages, "epochs": epochs, "samples": 100 * epochs,
                "train_s_this_leg": 1.0, "metrics": metrics, **extra}  # fmt: skip

    rows = [row(1, 10.0), row(2, 20.0), row(1, 30.0, rerun="day 2"), row(2, 40.0, stages=2)]
    by = grouped([r for r in rows if r["stages"] == 3])
    assert sorted(by) == [("spd", ""), ("spd", "day 2")] and len(by["spd", ""][1]) == 1
    table = summary(by)
    assert "| spd | 1 | 100 | 1 | 10.0 ± 0.0 (10.0)" in table
    assert "| spd (rerun day 2) | 1 | 100 | 1 | 30.0 ± 0.0 (30.0)" in table
    assert [(k, r["metrics"]["add(-s)"]) for k, r in stages_axis(rows)] == [(2, 40.0), (3, 20.0)]
    plot(rows, tmp_path, 3)
    assert (tmp_path / "curve.png").stat().st_size > 0 and "rerun day 2" in (
        tmp_path / "summary.md"
    ).read_text()


def test_a_leg_cut_by_a_stop_counts_the_time_its_resume_keeps(tmp_path, monkeypatch):
    """A leg cut by a stop, even a SIGKILL, keeps what it trained up to the checkpoint its resume continues
    from: that part of its time belongs to the leg's training time, the part after it (done again) does
    not. The time travels in the checkpoint, through the safe (weights-only) load that resumes a run."""
    import time

    import torch

    sys.path.insert(0, str(SCRIPT.parent))
    from crossover import METER_STATE_KEY, cut_legs_seconds, leg_meter

    clock = [1000.0]
    monkeypatch.setattr(time, "perf_counter", lambda: clock[0])
    key = ["spd", 0, 6, 4, None]
    cut = leg_meter(key)
    cut.on_train_batch_end(None, None, None, {"R": torch.zeros(8, 3, 3)}, 0)
    clock[0] = 1100.0  # an epoch ends 100 s into the attempt: its checkpoint is saved
    torch.save({"callbacks": {cut.state_key: cut.state_dict()}}, tmp_path / "last.ckpt")
    clock[0] = 1150.0  # the attempt is killed 50 s later
    saved = torch.load(tmp_path / "last.ckpt", weights_only=True)["callbacks"][METER_STATE_KEY]

    clock[0] = 2000.0
    resumed = leg_meter(key)
    resumed.load_state_dict(saved)
    clock[0] = 2030.0
    assert resumed.samples == 8 and resumed.leg_seconds() == 130.0  # 100 kept + 30 of this attempt
    next_leg = leg_meter(["spd", 0, 6, 8, None])
    next_leg.load_state_dict(saved)
    assert next_leg.samples == 8 and next_leg.leg_seconds() == 0.0  # the next leg starts its own clock
    older = leg_meter(key)
    older.load_state_dict({"samples": 54000})  # a checkpoint of before the time was kept
    assert older.samples == 54000 and older.leg_seconds() == 0.0

    # such older attempts' kept time, as recorded in DIR/cut_legs.jsonl, counts for their own leg only
    cuts = [
        {"key": ["spd", 0, 6, 4, None], "train_s_kept": 100.0},
        {"key": ["spd", 0, 6, 4, None], "train_s_kept": 5.0},
    ]
    cuts += [
        {"key": ["gap_mlp", 0, 6, 4, None], "train_s_kept": 70.0},
        {"key": ["spd", 0, 6, 2, None], "train_s_kept": 9.0},
    ]
    (tmp_path / "cut_legs.jsonl").write_text("".join(json.dumps(c) + "\n" for c in cuts))
    assert cut_legs_seconds(tmp_path, ["spd", 0, 6, 4, None]) == 105.0
    assert cut_legs_seconds(tmp_path, ["spd", 0, 7, 4, None]) == 0.0
