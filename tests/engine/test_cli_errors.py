"""Errors reach the user as one line naming the file or argument, never as a traceback (issue 11: 10-12)."""

from __future__ import annotations

import shutil

import pytest
import torch

from cov2pose.cli import main

NO_GPU = pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without a CUDA device")


@pytest.mark.parametrize("workers", [0, 1])
def test_a_zero_byte_image_met_while_training_is_one_line(
    tiny_dataset, tiny_train_argv, one_line_error, tmp_path, workers
):
    root = tmp_path / "data"
    shutil.copytree(tiny_dataset, root)
    bad = sorted((root / "train_pbr" / "000000" / "rgb").glob("*.png"))[5]  # not the first: met in the loop
    bad.write_bytes(b"")
    overrides = [f"data.num_workers={workers}", "trainer.limit_train_batches=null"]
    assert main(tiny_train_argv(tmp_path / "run", *overrides, root=root)) == 2
    err = one_line_error("train")
    assert str(bad) in err and "cannot decode the image" in err


def test_a_zero_byte_image_given_to_predict_is_one_line(command_argv, one_line_error, tmp_path):
    bad = tmp_path / "empty.png"
    bad.write_bytes(b"")
    argv = command_argv("predict", tmp_path / "p.csv")
    argv[2] = str(bad)  # the input
    assert main(argv) == 2
    assert str(bad) in one_line_error("predict")


@NO_GPU
@pytest.mark.parametrize("command", ["evaluate", "predict"])
def test_device_cuda_without_a_gpu_is_one_line(command, command_argv, one_line_error, tmp_path):
    out = tmp_path / ("eval" if command == "evaluate" else "p.csv")
    assert main(command_argv(command, out, "--device", "cuda")) == 2
    assert "--device cuda: no CUDA device is available" in one_line_error(command)
    assert not out.exists()


@NO_GPU
def test_train_on_a_gpu_without_one_is_one_line(tiny_train_argv, one_line_error, tmp_path):
    assert main(tiny_train_argv(tmp_path / "run", "trainer.accelerator=gpu")) == 2
    assert "no CUDA device is available" in one_line_error("train")
    assert not (tmp_path / "run").exists()


def test_a_device_that_is_none_is_named(command_argv, one_line_error, tmp_path):
    assert main(command_argv("evaluate", tmp_path / "eval", "--device", "gpu0")) == 2
    assert "--device gpu0" in one_line_error("evaluate")


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "demo", "--resume", "auto", "data.objects=[]"],
        ["train", "--resume", "auto", "demo", "data.objects=[]"],
        ["train", "demo", "data.objects=[]", "--resume", "auto"],
    ],
)
def test_train_options_may_come_anywhere_among_the_overrides(argv, one_line_error):
    assert main(argv) == 2  # argparse's "unrecognized arguments" would be a SystemExit
    assert "data.objects=[]: expected a non-empty list" in one_line_error("train")


def test_demo_options_may_come_after_overrides(one_line_error, tmp_path):
    assert main(["demo", "model.backbone=efficientnet_b99", "--out", str(tmp_path / "d"), "--quick"]) == 2
    assert "unknown backbone" in one_line_error("demo")


@pytest.mark.parametrize(
    "command, option, value",
    [
        ("predict", "--batch-size", "0"),
        ("predict", "--batch-size", "-3"),  # was: "wrote 0 poses", exit 0
        ("evaluate", "--batch-size", "0"),
        ("evaluate", "--num-vis", "-1"),
    ],
)
def test_a_count_out_of_range_is_named_and_nothing_is_written(
    command, option, value, command_argv, one_line_error, tmp_path
):
    out = tmp_path / ("eval" if command == "evaluate" else "p.csv")
    assert main(command_argv(command, out, option, value)) == 2
    assert f"{option}={value}: expected an integer >=" in one_line_error(command)
    assert not out.exists()


def test_an_evaluation_that_fails_midway_leaves_no_folder(
    command_argv, one_line_error, monkeypatch, tmp_path
):
    from cov2pose.engine.inference import evaluation

    def fails(*args, **kwargs):
        raise ValueError("a sample that cannot be read")

    monkeypatch.setattr(evaluation, "_predict_split", fails)
    out = tmp_path / "eval"
    assert main(command_argv("evaluate", out)) == 2
    assert "a sample that cannot be read" in one_line_error("evaluate")
    assert not out.exists()  # no marker and no vis/ that would look like a result
