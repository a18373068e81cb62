"""Every command that writes refuses a folder it did not write, and never replaces an input (issue 11: 1-3).

The rule (README, "Using it"): a command writes into a new or empty folder, or into one that carries its own
``.cov2pose.json`` marker, and there replaces only what it owns; anything else is refused with one line saying
that nothing was changed.
"""

from __future__ import annotations

import json
import shutil

import pytest

from cov2pose.cli import main

NOTHING_CHANGED = "nothing was changed"


def _tree(folder):
    """Every file below ``folder`` with its bytes: what a refused command must leave as it was."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _foreign(tmp_path, name="mine"):
    folder = tmp_path / name
    folder.mkdir()
    (folder / "notes.txt").write_text("keep me")
    (folder / "results.csv").write_text("my own results\n")
    (folder / "report.md").write_text("# my report\n")
    (folder / "config.yaml").write_text("my: config\n")
    return folder


def _argv(command, folder, train_argv, command_argv):
    if command == "synth":
        return ["synth", str(folder), *"--train 1 --test 1 --overwrite".split()]
    if command == "train":
        return train_argv(folder)
    if command == "evaluate":
        return command_argv("evaluate", folder)
    if command == "predict":
        return command_argv("predict", folder / "new.csv", "--vis", str(folder))
    if command == "ablate":
        return ["ablate", "--study", "paper", "--config", "demo", "--out", str(folder), "--no-progress"]
    if command == "figure1":
        return ["figure1", "--out", str(folder), "--no-progress"]
    if command == "score":  # the results of an evaluate beside the folder
        evaluated = folder.parent / "evaluated"
        assert main(command_argv("evaluate", evaluated, "--no-progress", "--num-vis", "0")) == 0
        data = command_argv("evaluate", folder)[3]
        return ["score", str(evaluated / "results.csv"), "--data", data, "--out", str(folder)]
    return [command, "--out", str(folder), "--quick", "--no-progress"]


@pytest.mark.parametrize(
    "command",
    [
        "synth",
        "train",
        "evaluate",
        "predict",
        "demo",
        "benchmark",
        "ablate",
        "figure1",
        "score",
    ],
)
def test_every_writing_command_refuses_a_folder_it_did_not_write(
    command, tiny_train_argv, command_argv, one_line_error, tmp_path
):
    folder = _foreign(tmp_path)
    before = _tree(folder)
    assert main(_argv(command, folder, tiny_train_argv, command_argv)) == 2
    assert NOTHING_CHANGED in one_line_error(command)
    assert _tree(folder) == before


def test_synth_overwrite_never_touches_a_real_bop_dataset(tiny_dataset, one_line_error, tmp_path):
    real = tmp_path / "lmo"
    shutil.copytree(tiny_dataset, real)
    (real / ".cov2pose.json").unlink()
    info = json.loads((real / "dataset_info.json").read_text())
    (real / "dataset_info.json").unlink()  # a BOP dataset from elsewhere: no marker, no generator stamp
    before = _tree(real)
    argv = ["synth", str(real), *"--overwrite --train 1 --test 1 --width 64 --height 48".split()]
    assert main(argv) == 2
    assert "has no .cov2pose.json marker" in one_line_error("synth")
    assert _tree(real) == before
    # a dataset synth wrote before markers existed is still its own
    (real / "dataset_info.json").write_text(json.dumps(info))
    assert main(argv) == 0
    assert json.loads((real / ".cov2pose.json").read_text())["command"] == "synth"


def test_predict_never_writes_over_an_input(untrained_checkpoint, tiny_dataset, one_line_error, tmp_path):
    images = tmp_path / "images"
    shutil.copytree(tiny_dataset / "test" / "000000" / "rgb", images)
    before = _tree(images)
    first = sorted(images.glob("*.png"))[0]
    cases = [
        (images, first),
        (images, images / ".." / images.name / first.name),
        (images, images / "new.png"),
    ]
    for given, out in [*cases, (first, first)]:
        assert main(["predict", str(untrained_checkpoint), str(given), "--out", str(out), "--overwrite"]) == 2
        assert "is one of the inputs" in one_line_error("predict")
    assert _tree(images) == before


def test_predict_replaces_an_existing_results_file_only_when_asked(command_argv, one_line_error, tmp_path):
    out = tmp_path / "results.csv"
    out.write_text("mine\n")
    assert main(command_argv("predict", out)) == 2
    assert "file exists; pass --overwrite" in one_line_error("predict")
    assert out.read_text() == "mine\n"
    assert main(command_argv("predict", out, "--overwrite")) == 0
    assert out.read_text().startswith("scene_id,im_id,obj_id")


def test_evaluate_writes_again_into_its_own_folder_and_keeps_other_files(command_argv, tmp_path):
    out = tmp_path / "eval"
    assert main(command_argv("evaluate", out, "--num-vis", "2")) == 0
    first = {p.name for p in (out / "vis").iterdir()}
    (out / "vis" / "mine.png").write_bytes(b"my picture")
    (out / "notes.txt").write_text("mine")
    assert main(command_argv("evaluate", out, "--num-vis", "1")) == 0
    assert (out / "notes.txt").read_text() == "mine"  # not its own: kept
    assert (out / "vis" / "mine.png").read_bytes() == b"my picture"  # not written by evaluate: kept
    second = {p.name for p in (out / "vis").iterdir()} - {"mine.png"}
    assert len(second) < len(first)  # the first run's pictures that the second did not draw are gone
    assert json.loads((out / ".cov2pose.json").read_text())["command"] == "evaluate"


@pytest.mark.parametrize(
    "override, message",
    [
        ("data.objects=[99]", "object 99"),
        ("model.weights=/nonexistent/b6.safetensors", "b6.safetensors"),
    ],
)
def test_a_failed_train_leaves_nothing_behind(tiny_train_argv, one_line_error, tmp_path, override, message):
    out = tmp_path / "run"
    argv = tiny_train_argv(out, override)
    if "weights" in override:
        argv.remove("model.pretrained=false")
    assert main(argv) == 2
    assert message in one_line_error("train")
    assert not out.exists()


def test_bad_annotations_stop_train_before_it_writes(tiny_dataset, tiny_train_argv, one_line_error, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(tiny_dataset, root)
    cameras_file = root / "train_pbr" / "000000" / "scene_camera.json"
    cameras = json.loads(cameras_file.read_text())
    cameras["7"]["cam_K"] = [0.0] * 9
    cameras_file.write_text(json.dumps(cameras))
    out = tmp_path / "run"
    assert main(tiny_train_argv(out, root=root)) == 2
    assert "scene_camera.json: scene 0, image 7: 'cam_K'" in one_line_error("train")
    assert not out.exists()


def test_train_refuses_a_foreign_config_and_continues_its_own_run(tiny_train_argv, one_line_error, tmp_path):
    out = _foreign(tmp_path, "run")
    before = _tree(out)
    assert main(tiny_train_argv(out)) == 2
    assert NOTHING_CHANGED in one_line_error("train")
    assert _tree(out) == before
    own = tmp_path / "own"
    assert main(tiny_train_argv(own)) == 0
    (own / "notes.txt").write_text("mine")
    assert main(tiny_train_argv(own, "trainer.max_epochs=2", "trainer.resume=auto")) == 0
    assert (own / "notes.txt").read_text() == "mine"
