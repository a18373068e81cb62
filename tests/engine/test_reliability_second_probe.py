"""Issue 19, the second hostile probe: the file and data defects (1, 2, 4, 7, 8, 9, 11, 12, 14, 15, 18 and
the "also seen" items of the files and data). ``pytest -k defect19`` selects them.

Each test repeats the probe's case on the tiny fixtures and checks what the user must see: a one-line error
naming the file, or the result left as it was.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import threading
import zlib

import numpy as np
import pytest
import torch
from PIL import Image

from cov2pose.cli import main


def _tree(folder):
    """Every file below ``folder`` with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _synth(out, *extra):
    argv = ["synth", str(out), *"--train 2 --test 1 --width 64 --height 48 --occluders 0".split(), *extra]
    return main(argv)


# ------------------------------------------------------------------ data lost
def test_defect19_1_predict_never_writes_over_its_checkpoint(
    command_argv, untrained_checkpoint, one_line_error
):
    before = untrained_checkpoint.read_bytes()
    assert main(command_argv("predict", untrained_checkpoint, "--overwrite")) == 2
    assert "is one of the inputs" in one_line_error("predict")
    assert untrained_checkpoint.read_bytes() == before


def test_defect19_2_a_failed_evaluate_leaves_the_previous_results(
    command_argv, tiny_dataset, untrained_checkpoint, one_line_error, tmp_path
):
    out = tmp_path / "EV"
    assert main(command_argv("evaluate", out, "--num-vis", "2", "--no-progress")) == 0
    before = _tree(out)
    assert {"results.csv", "metrics.json", "report.md"} <= set(before)
    bad = tmp_path / "bad"
    shutil.copytree(tiny_dataset, bad)
    last = sorted((bad / "test" / "000000" / "rgb").glob("*.png"))[-1]
    last.write_bytes(b"")  # found only when the run reaches it
    argv = ["evaluate", str(untrained_checkpoint), "--data", str(bad), "--out", str(out), "--no-progress"]
    assert main(argv) == 2
    assert last.name in one_line_error("evaluate")
    assert _tree(out) == before


def test_defect19_2_the_write_rule_in_one_place(tmp_path):
    """_files.writing_into: a failed run changes nothing; a run replaces exactly what it wrote last time."""
    from cov2pose._files import MARKER, writing_into

    out = tmp_path / "out"
    with writing_into(out, "evaluate") as staging:
        (staging / "sub").mkdir()
        (staging / "a.txt").write_text("1")
        (staging / "sub" / "b.txt").write_text("1")
    (out / "mine.txt").write_text("mine")
    before = _tree(out)
    with pytest.raises(RuntimeError), writing_into(out, "evaluate") as staging:
        (staging / "a.txt").write_text("2")
        raise RuntimeError("the run fails")
    assert _tree(out) == before
    with pytest.raises(FileExistsError, match="mine.txt: exists and was not written by"):
        with writing_into(out, "evaluate") as staging:
            (staging / "mine.txt").write_text("theirs")
    assert _tree(out) == before
    with writing_into(out, "evaluate") as staging:
        (staging / "a.txt").write_text("3")
    after = _tree(out)
    assert after.pop(MARKER) and after == {"a.txt": b"3", "mine.txt": b"mine"}  # sub/b.txt: its own, gone
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "a.txt", "mine.txt"]


def test_defect19_4_synth_overwrite_removes_only_what_synth_wrote(tiny_dataset, tmp_path):
    out = tmp_path / "S"
    shutil.copytree(tiny_dataset, out)  # a dataset synth wrote: 20 training images
    mine = [out / "train_pbr" / "mine.txt", out / "models" / "notes.txt", out / "test" / "000000" / "x.txt"]
    for path in mine:
        path.write_text("keep me")
    assert (out / "train_pbr" / "000000" / "rgb" / "000019.png").is_file()
    assert _synth(out, "--overwrite") == 0  # now 2 training images
    assert all(path.read_text() == "keep me" for path in mine)
    assert not (out / "train_pbr" / "000000" / "rgb" / "000019.png").exists()  # synth's own: gone
    assert (out / "train_pbr" / "000000" / "rgb" / "000001.png").is_file()
    assert not list(out.glob(".cov2pose-*"))  # no staging or backup folder left


def test_defect19_also_synth_killed_before_its_first_dataset_is_incomplete(
    tiny_dataset, one_line_error, tmp_path
):
    """An old-style interrupted synth (parts in place, no dataset_info.json): "incomplete", by name."""
    from cov2pose.data.bop import load_models_info

    partial = tmp_path / "P"
    shutil.copytree(tiny_dataset, partial)
    (partial / "dataset_info.json").unlink()
    assert _synth(partial) == 2
    assert "incomplete dataset" in one_line_error("synth")
    with pytest.raises(ValueError, match="P: an incomplete dataset of `cov2pose synth`"):
        load_models_info(partial)  # what train and evaluate read first
    # a synth killed while it wrote its staging folder: nothing there to keep, the rerun just writes
    from cov2pose.data.synthetic.generator import writing_dataset

    killed = tmp_path / "K"
    killed.mkdir()
    shutil.copy(tiny_dataset / ".cov2pose.json", killed / ".cov2pose.json")
    (killed / ".cov2pose-staging-0000dead" / "train_pbr").mkdir(parents=True)
    with writing_dataset(killed, overwrite=False) as staging:
        (staging / "dataset_info.json").write_text("{}")
    assert sorted(p.name for p in killed.iterdir()) == [".cov2pose.json", "dataset_info.json"]


# -------------------------------------------------------------- silently wrong
def test_defect19_7_cached_features_check_the_image_size(tiny_dataset, tiny_train_argv, capsys, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(tiny_dataset, root)
    image = root / "train_pbr" / "000000" / "rgb" / "000003.png"
    Image.fromarray(np.zeros((120, 160, 3), np.uint8)).save(image)
    cache = ["data.cache_features=true", "model.trainable_stages=1", f"data.cache_dir={tmp_path / 'cache'}"]
    assert main(tiny_train_argv(tmp_path / "run", *cache, root=root)) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]  # after the "caching ..." line
    assert error.startswith("cov2pose train: ") and error.endswith(
        "000003.png: image is 160x120 (WxH) but this dataset's images are 128x96; expected one image size "
        "per dataset"
    )
    assert not (tmp_path / "run").exists()  # a failed train into a new folder leaves none (also seen)


def _bmp_images(folder, count=3):
    """Uncompressed images: an edit keeps the file size, as a same-size edit does."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    paths = [folder / f"{i:06d}.bmp" for i in range(count)]
    for path in paths:
        Image.fromarray(rng.integers(0, 256, (8, 10, 3), dtype=np.uint8)).save(path)
    return paths


class _Net:
    """A frozen 1x1 convolution as the feature extractor; counts its computations."""

    def __init__(self):
        torch.manual_seed(0)
        self.net, self.calls = torch.nn.Conv2d(3, 4, 1), 0

    def __call__(self, paths):
        from cov2pose.data.base import read_rgb

        self.calls += 1
        images = [torch.from_numpy(read_rgb(p)).permute(2, 0, 1).float()[None] / 255 for p in paths]
        with torch.no_grad():
            return torch.cat([self.net(image) for image in images])


def test_defect19_7_the_feature_cache_keys_on_content(tmp_path):
    from cov2pose.engine.training.feature_cache import FeatureCache

    paths, net = _bmp_images(tmp_path / "rgb"), _Net()
    cache = FeatureCache(tmp_path / "cache", {"size": 8}, [net.net])
    before, rows = cache.features(paths, net)
    stat = os.stat(paths[1])
    Image.fromarray(np.zeros((8, 10, 3), np.uint8)).save(paths[1])  # same size in bytes
    os.utime(paths[1], ns=(stat.st_atime_ns, stat.st_mtime_ns))  # what cp -p and tar -x do
    assert os.stat(paths[1]).st_size == stat.st_size
    after, _ = cache.features(paths, net)
    assert net.calls == 2
    row = rows[str(paths[1].resolve())]
    bias = net.net.bias.detach()[:, None, None].expand(4, 8, 10)  # a black image gives the bias alone
    torch.testing.assert_close(after[row].float(), bias, rtol=2e-3, atol=2e-3)
    assert not torch.equal(before[row], after[row])


def test_defect19_8_grey_16_bit_and_transparent_images_are_refused_by_name(tmp_path):
    from cov2pose.data.base import read_rgb

    grey16 = tmp_path / "grey16.png"
    Image.fromarray(np.full((6, 8), 1000, np.uint16)).save(grey16)  # would read as all white
    with pytest.raises(OSError, match=r"grey16.png: image has 1 channel\(s\) \(mode I"):
        read_rgb(grey16)
    rgb = np.random.default_rng(0).integers(0, 256, (6, 8, 3), dtype=np.uint8)
    rgba = np.concatenate([rgb, np.full((6, 8, 1), 255, np.uint8)], axis=2)
    Image.fromarray(rgba).save(tmp_path / "opaque.png")
    np.testing.assert_array_equal(read_rgb(tmp_path / "opaque.png"), rgb)  # alpha 255 everywhere: exact
    rgba[2, 3, 3] = 0
    Image.fromarray(rgba).save(tmp_path / "holes.png")
    with pytest.raises(OSError, match="holes.png: .* with transparent pixels"):
        read_rgb(tmp_path / "holes.png")


def test_defect19_9_predict_gives_every_image_its_own_im_id(untrained_checkpoint, tiny_dataset, tmp_path):
    from cov2pose.engine.inference.prediction import predict

    images = tmp_path / "images"
    images.mkdir()
    source = sorted((tiny_dataset / "test" / "000000" / "rgb").glob("*.png"))
    shutil.copy(source[0], images / "000001.png")
    shutil.copy(source[1], images / "img.png")
    rows = predict(untrained_checkpoint, [images], tmp_path / "p.csv", progress=False)
    assert sorted(r["im_id"] for r in rows) == [1, 2]
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(source[2], other / "1.png")
    with pytest.raises(ValueError, match=r"000001.png and .*other/1.png: both would be im_id 1"):
        predict(untrained_checkpoint, [images, other], tmp_path / "q.csv", progress=False)


def test_defect19_11_synth_refuses_an_object_beyond_the_far_plane(one_line_error, tmp_path):
    import trimesh

    mesh = tmp_path / "huge.obj"
    trimesh.creation.box(extents=(100_000.0, 80_000.0, 60_000.0)).export(mesh)  # 100 m, read as mm
    assert _synth(tmp_path / "X", "--mesh", str(mesh)) == 2
    assert "huge" in (err := one_line_error("synth")) and "far plane" in err
    assert not (tmp_path / "X").exists()


@pytest.mark.parametrize(
    "field, value, message",
    [
        (3, "nan", "score"),
        (4, "nan 0 0 0 1 0 0 0 1", "R"),
        (5, "0 0 inf", "t,"),
        (0, "-3", "non-negative"),
        (4, "5 0 0 0 5 0 0 0 5", "not a rotation"),
    ],
)
def test_defect19_12_the_results_reader_refuses_what_the_writer_refuses(tmp_path, field, value, message):
    from cov2pose.data.results import HEADER, read_results_csv, write_results_csv

    fields = ["0", "1", "1", "1.0", "1 0 0 0 1 0 0 0 1", "1 2 300", "0.1"]
    good = dict(zip(("scene_id", "im_id", "obj_id", "score", "R", "t", "time"), fields, strict=True))
    fields[field] = value
    path = tmp_path / "r.csv"
    path.write_text(f"{HEADER}\n{','.join(fields)}\n")
    with pytest.raises(ValueError, match=rf"r.csv:2: .*{message}"):
        read_results_csv(path)
    row = {**good, list(good)[field]: value}
    row["R"], row["t"] = (np.array(row[k].split(), dtype=float) for k in ("R", "t"))
    with pytest.raises(ValueError, match=message):  # the writer refuses the same row
        write_results_csv(tmp_path / "w.csv", [row])


def test_defect19_also_results_csv_not_utf8_names_the_file(tmp_path):
    from cov2pose.data.results import read_results_csv

    path = tmp_path / "latin1.csv"
    path.write_bytes("scene_id,im_id,obj_id,score,R,t,time\n0,1,1,0.5,é".encode("latin-1"))
    with pytest.raises(ValueError, match="latin1.csv: not UTF-8 text"):
        read_results_csv(path)


def test_defect19_also_evaluate_compares_the_camera_k(
    untrained_checkpoint, tiny_dataset, one_line_error, tmp_path
):
    root = tmp_path / "otherK"
    shutil.copytree(tiny_dataset, root)
    cameras_file = root / "test" / "000000" / "scene_camera.json"
    cameras = json.loads(cameras_file.read_text())
    for entry in cameras.values():
        entry["cam_K"][0] *= 1.5  # another lens, same image size
    cameras_file.write_text(json.dumps(cameras))
    argv = ["evaluate", str(untrained_checkpoint), "--data", str(root), "--out", str(tmp_path / "EV")]
    assert main([*argv, "--no-progress"]) == 2
    assert "is not the one" in one_line_error("evaluate")
    assert not (tmp_path / "EV").exists()


# ------------------------------------------------------------- raw tracebacks
def _png_claiming(path, width, height):
    """A 1x1 PNG whose header says ``width`` x ``height``."""
    Image.new("RGB", (1, 1)).save(path)
    data = bytearray(path.read_bytes())
    ihdr = data[12:29]  # type and content of the IHDR chunk
    ihdr[4:12] = struct.pack(">II", width, height)
    data[12:29] = ihdr
    data[29:33] = struct.pack(">I", zlib.crc32(bytes(ihdr)))
    path.write_bytes(bytes(data))


def test_defect19_14_a_huge_image_header_is_a_one_line_error(untrained_checkpoint, one_line_error, tmp_path):
    from cov2pose.data.base import ImageReadError, read_rgb

    bomb = tmp_path / "bomb.png"
    _png_claiming(bomb, 30000, 30000)
    with pytest.raises(ImageReadError, match="bomb.png: cannot decode the image: Image size"):
        read_rgb(bomb)  # the reader of train and evaluate
    assert main(["predict", str(untrained_checkpoint), str(bomb), "--out", str(tmp_path / "p.csv")]) == 2
    assert "bomb.png" in one_line_error("predict")


def test_defect19_15_a_symlink_loop_among_predict_inputs(
    untrained_checkpoint, tiny_dataset, one_line_error, tmp_path
):
    images = tmp_path / "images"
    images.mkdir()
    shutil.copy(sorted((tiny_dataset / "test" / "000000" / "rgb").glob("*.png"))[0], images / "000000.png")
    (images / "loop.png").symlink_to(images / "loop.png")
    assert main(["predict", str(untrained_checkpoint), str(images), "--out", str(tmp_path / "p.csv")]) == 2
    assert "loop.png" in one_line_error("predict")


def test_defect19_also_a_fifo_named_png_does_not_hang_predict(untrained_checkpoint, tmp_path):
    from cov2pose.engine.inference.prediction import predict

    os.mkfifo(tmp_path / "pipe.png")
    outcome = []

    def run():
        try:
            predict(untrained_checkpoint, [tmp_path], tmp_path / "p.csv", progress=False)
        except Exception as exc:
            outcome.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout=30)
    assert not thread.is_alive(), "predict blocks on a FIFO"
    assert "pipe.png: not a regular file" in str(outcome[0])


def test_defect19_18_a_corrupt_cache_entry_is_rebuilt(tmp_path):
    from cov2pose.engine.training.feature_cache import FeatureCache

    paths, net = _bmp_images(tmp_path / "rgb"), _Net()
    cache = FeatureCache(tmp_path / "cache", {"size": 8}, [net.net])
    good, _ = cache.features(paths, net)
    file = cache.path(sorted(str(p.resolve()) for p in paths))
    file.write_bytes(file.read_bytes()[: file.stat().st_size // 2])  # a cut copy, a full disk
    again, _ = cache.features(paths, net)
    assert net.calls == 2
    torch.testing.assert_close(again, good, rtol=0, atol=0)
    assert cache.features(paths, net)[0].shape == good.shape and net.calls == 2  # the rebuilt file is read
