"""`cov2pose two-stage`: both stages on a BOP dataset the command did not render (the tiny dataset)."""

from __future__ import annotations

import json

SMALL_SECOND_STAGE = [
    "demo.second_stage.size=48",
    "demo.second_stage.overrides=[trainer.max_epochs=1,trainer.limit_train_batches=2]",
]


def _listing(root) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in sorted(root.rglob("*"))}


def test_two_stage_runs_on_a_bop_dataset_it_leaves_untouched(tiny_dataset, tiny_train_argv, tmp_path, capsys):
    """Both stages from the command line on the tiny dataset. Its one-batch first model's poses mostly
    project outside the images (none boxed when written): a target without a box is a miss, not skipped."""
    from cov2pose.cli import main
    from cov2pose.data.bop_io import load_scene
    from cov2pose.data.results import read_results_csv

    before, out = _listing(tiny_dataset), tmp_path / "two"
    # the tiny `cov2pose train` line (its trainer.out_dir is replaced by the command's OUT/run)
    argv = ["two-stage", *tiny_train_argv(tmp_path / "unused")[1:], *SMALL_SECOND_STAGE]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    assert _listing(tiny_dataset) == before  # nothing written into the user's dataset
    assert "cov2pose two-stage finished" in capsys.readouterr().out
    assert (out / "run" / "obj_000001" / "best.safetensors").is_file() and not (tmp_path / "unused").exists()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["two_stage"]["data"] == str(tiny_dataset)
    targets = {(0, i.im_id) for i in load_scene(tiny_dataset / "test" / "000000").instances}
    first = read_results_csv(out / "results_first_stage.csv")
    assert {(r["scene_id"], r["im_id"]) for r in first} == targets
    boxed = json.loads((out / "second_stage" / "boxes.json").read_text())
    missed = metrics["second_stage"]["per_object"]["1"]["targets_missed"]
    assert missed == len(targets) - len(boxed) and metrics["mean"]["add(-s)"] <= 100.0 * len(boxed) / len(
        targets
    )
    report = (out / "report.md").read_text()
    assert "## Two stages" in report and f"on {tiny_dataset}" in report


def test_the_second_stage_trains_on_the_config_data_root(tiny_dataset, tiny_train_argv, tmp_path):
    """The second stage on a dataset outside its folder, from a first stage that estimated the true poses:
    a crop model is trained and its poses come back in the source images' ids."""
    from cov2pose.data.bop_io import load_scene
    from cov2pose.data.results import read_results_csv, write_results_csv
    from cov2pose.engine.studies.second_stage import FIRST_RESULTS, run_second_stage, two_stage_config

    out = tmp_path / "two"
    truth = [{"scene_id": 0, "im_id": i.im_id, "obj_id": i.obj_id, "R": i.R, "t": i.t}
             for i in load_scene(tiny_dataset / "test" / "000000").instances]  # fmt: skip
    out.mkdir()
    write_results_csv(out / FIRST_RESULTS, truth)
    overrides = [*tiny_train_argv(tmp_path / "unused")[2:], *SMALL_SECOND_STAGE]  # `train demo` left out
    cfg = two_stage_config("demo", out, overrides, False)
    second = run_second_stage(cfg, out, "demo", overrides, False)
    assert second["per_object"]["1"]["count"] == len(truth) and second["boxes"].endswith(
        f"{len(truth)} estimates"
    )
    assert (out / "second_stage" / "obj_000001" / "run" / "obj_000001" / "best.safetensors").is_file()
    back = read_results_csv(out / "results.csv")
    assert sorted((r["obj_id"], r["im_id"]) for r in back) == sorted((r["obj_id"], r["im_id"]) for r in truth)


def test_the_first_stage_takes_its_share_and_the_command_line_wins(tmp_path):
    from cov2pose.engine.studies.second_stage import two_stage_config

    cfg = two_stage_config("benchmark", tmp_path, [], False)  # benchmark.yaml: 3 of the first stage's epochs
    assert cfg.demo.second_stage.enabled and cfg.trainer.max_epochs == 3
    assert cfg.trainer.out_dir == str(tmp_path / "run")
    assert two_stage_config("benchmark", tmp_path, ["trainer.max_epochs=2"], False).trainer.max_epochs == 2
    assert two_stage_config("demo", tmp_path, [], False).demo.second_stage.enabled  # on for any config


def test_two_stage_refuses_what_it_cannot_run_before_writing(tiny_dataset, tmp_path, one_line_error):
    from cov2pose.cli import main

    out = tmp_path / "two"
    assert main(["two-stage", "demo", "--out", str(out), "data.root=null"]) == 2
    assert "data.root" in one_line_error("two-stage")
    assert (
        main(["two-stage", "demo", "--out", str(out), f"data.root={tiny_dataset}", "data.kind=cambridge"])
        == 2
    )
    assert "BOP dataset" in one_line_error("two-stage")
    assert (
        main(["two-stage", "demo", "--out", str(out), f"data.root={tiny_dataset}", "data.objects=[7]"]) == 2
    )
    assert "no object 7" in one_line_error("two-stage")
    assert not out.exists()
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep")
    assert main(["two-stage", "demo", "--out", str(foreign), f"data.root={tiny_dataset}"]) == 2
    one_line_error("two-stage")
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]


def _models(root) -> dict[str, int]:
    """The weights and training states under ``root`` (not its logs, which a resumed run adds to)."""
    return {k: v for k, v in _listing(root).items() if k.endswith((".safetensors", ".ckpt", "best.json"))}


def _trained_epochs(run_dir) -> int:
    """The epochs the run's last checkpoint has finished (a Lightning checkpoint: weights_only loads it)."""
    import torch

    state = torch.load(run_dir / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    return int(state["epoch"]) + 1


def test_resume_keeps_what_finished_and_trains_on_what_has_epochs_left(
    tiny_dataset, tiny_train_argv, tmp_path, capsys, one_line_error
):
    """``--resume`` on a finished run trains nothing again (the models' files untouched, the same poses);
    with one more epoch in the config the first model trains that epoch on from its checkpoint; a run
    without ``--resume`` refuses the folder."""
    from cov2pose.cli import main

    out = tmp_path / "two"
    argv = ["two-stage", *tiny_train_argv(tmp_path / "unused")[1:], *SMALL_SECOND_STAGE]
    argv += ["--out", str(out), "--no-progress"]
    first_run = out / "run" / "obj_000001"
    assert main(argv) == 0
    models, poses = _models(first_run), (out / "results.csv").read_text()
    crops = _listing(out / "second_stage" / "obj_000001" / "crops")
    assert main([*argv, "--resume"]) == 0
    assert _models(first_run) == models and (out / "results.csv").read_text() == poses
    assert _listing(out / "second_stage" / "obj_000001" / "crops") == crops  # the same boxes: kept
    assert json.loads((out / "metrics.json").read_text())["two_stage"]["resumed"] is True
    assert "(resumed: `--resume`)" in (out / "report.md").read_text()
    assert _trained_epochs(first_run) == 1
    assert main([*argv, "--resume", "trainer.max_epochs=2"]) == 0
    assert _trained_epochs(first_run) == 2
    models, _ = _models(out), capsys.readouterr()
    assert main(argv) == 2  # a new run refuses the folder of a run: nothing overwritten
    assert "pass --resume" in one_line_error("two-stage") and _models(out) == models


def test_resumed_second_stage_crops_again_only_for_other_boxes_or_settings(
    tiny_dataset, tiny_train_argv, tmp_path
):
    """The second stage with ``trainer.resume=auto`` from the true poses: run again on the same poses,
    its crops and model are kept; with a target's estimate gone its crops are made again around the new
    boxes (one test crop fewer), and again with another jitter; the finished model is kept."""
    from cov2pose.data.bop_io import load_scene
    from cov2pose.data.results import write_results_csv
    from cov2pose.engine.studies.second_stage import FIRST_RESULTS, run_second_stage, two_stage_config

    out, folder = tmp_path / "two", tmp_path / "two" / "second_stage" / "obj_000001"
    truth = [{"scene_id": 0, "im_id": i.im_id, "obj_id": i.obj_id, "R": i.R, "t": i.t}
             for i in load_scene(tiny_dataset / "test" / "000000").instances]  # fmt: skip
    out.mkdir()
    write_results_csv(out / FIRST_RESULTS, truth)
    overrides = [*tiny_train_argv(tmp_path / "unused")[2:], *SMALL_SECOND_STAGE, "trainer.resume=auto"]
    cfg = two_stage_config("demo", out, overrides, False)
    assert run_second_stage(cfg, out, "demo", overrides, False)["per_object"]["1"]["count"] == len(truth)
    crops, model = _listing(folder / "crops"), _models(folder / "run")
    assert run_second_stage(cfg, out, "demo", overrides, False)["per_object"]["1"]["count"] == len(truth)
    assert _listing(folder / "crops") == crops and _models(folder / "run") == model
    write_results_csv(out / FIRST_RESULTS, truth[1:])
    assert run_second_stage(cfg, out, "demo", overrides, False)["per_object"]["1"]["count"] == len(truth) - 1
    assert _listing(folder / "crops") != crops and _models(folder / "run") == model
    jittered = [*overrides, "demo.second_stage.jitter=0.05"]
    crops, cfg = _listing(folder / "crops"), two_stage_config("demo", out, jittered, False)
    assert run_second_stage(cfg, out, "demo", jittered, False)["per_object"]["1"]["count"] == len(truth) - 1
    assert _listing(folder / "crops") != crops and _models(folder / "run") == model  # other crop settings


def test_an_interrupted_run_keeps_its_epochs_for_resume(
    tiny_dataset, tiny_train_argv, tmp_path, monkeypatch, capsys
):
    """Ctrl-C in the first model's second epoch: the command fails naming ``--resume``, the end of epoch 1
    stays in place, and ``--resume`` trains epoch 2 from it to the end of both stages."""
    import lightning.pytorch as pl

    import cov2pose.engine.training.run as training
    from cov2pose.cli import main

    class CtrlC(pl.Callback):
        def on_train_batch_end(self, trainer, *args):
            if trainer.global_step == 3:  # two steps an epoch: inside the second
                raise KeyboardInterrupt

    untouched = training.train
    monkeypatch.setattr(training, "train", lambda cfg, callbacks=None: untouched(cfg, callbacks=[CtrlC()]))
    out, first_run = tmp_path / "two", tmp_path / "two" / "run" / "obj_000001"
    argv = [
        "two-stage",
        *tiny_train_argv(tmp_path / "unused", "trainer.max_epochs=2")[1:],
        *SMALL_SECOND_STAGE,
    ]
    argv += ["--out", str(out), "--no-progress"]
    assert main(argv) == 2
    message = capsys.readouterr().err.strip().splitlines()[-1]  # after the first epoch's line
    assert message.startswith("cov2pose two-stage: ") and "interrupted in epoch 2/2" in message
    assert message.endswith("--resume` continues the whole run)")
    assert _trained_epochs(first_run) == 1 and not (out / "metrics.json").exists()
    monkeypatch.setattr(training, "train", untouched)
    assert main([*argv, "--resume"]) == 0
    assert _trained_epochs(first_run) == 2 and (out / "metrics.json").is_file()
