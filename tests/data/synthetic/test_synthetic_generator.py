"""generate_dataset / cov2pose synth: determinism, refusing to clobber, bad input, interrupted runs."""

from __future__ import annotations

import filecmp
from pathlib import Path

import numpy as np
import pytest
import trimesh
from synth_helpers import SMALL, read_json

from cov2pose.data.synthetic import DEFAULT_OBJECTS, generate_dataset, load_mesh_file, load_object_mesh

TINY = dict(n_train=3, n_test=2, width=64, height=48, images_per_scene=2, progress=False)


def all_files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def assert_identical_trees(a: Path, b: Path) -> None:
    files = all_files(a)
    assert files == all_files(b)
    _, mismatch, errors = filecmp.cmpfiles(a, b, files, shallow=False)
    assert not mismatch and not errors, mismatch[:5]


def test_same_seed_gives_identical_files_with_one_or_two_workers(small_dataset, tmp_path):
    again = generate_dataset(tmp_path / "two_workers", **{**SMALL, "workers": 2})
    assert_identical_trees(small_dataset, again)


def test_other_seed_gives_other_images(tmp_path):
    a = generate_dataset(tmp_path / "a", seed=1, **TINY)
    b = generate_dataset(tmp_path / "b", seed=2, **TINY)
    assert (a / "models" / "obj_000001.ply").read_bytes() == (b / "models" / "obj_000001.ply").read_bytes()
    assert (a / "train_pbr/000000/rgb/000000.png").read_bytes() != (
        b / "train_pbr/000000/rgb/000000.png"
    ).read_bytes()
    c = generate_dataset(tmp_path / "c", seed=1, **TINY)
    assert_identical_trees(a, c)


def test_non_empty_output_folder_is_refused_unless_overwrite(tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    for overwrite in (False, True):  # a folder synth did not write is refused even with overwrite
        with pytest.raises(FileExistsError, match="not empty .*nothing was changed"):
            generate_dataset(foreign, overwrite=overwrite, **TINY)
    assert all_files(foreign) == ["notes.txt"]
    out = tmp_path / "out"
    generate_dataset(out, objects=["mug"], **TINY)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="pass --overwrite"):
        generate_dataset(out, **TINY)
    generate_dataset(out, overwrite=True, objects=["mug"], **TINY)
    first = set(all_files(out))
    # a second overwrite with fewer images leaves no stale scene behind, and keeps foreign files
    generate_dataset(out, overwrite=True, objects=["mug"], **{**TINY, "n_train": 1})
    assert (out / "notes.txt").read_text() == "mine"
    assert not (out / "train_pbr" / "000001").exists() and (out / "train_pbr" / "000000").is_dir()
    assert set(all_files(out)) < first


def test_output_path_that_is_a_file_is_refused(tmp_path):
    path = tmp_path / "file"
    path.write_text("x")
    with pytest.raises(NotADirectoryError):
        generate_dataset(path, **TINY)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(width=0), ValueError, "width"),
        (dict(height=-3), ValueError, "height"),
        (dict(K=[[-50.0, 0, 30], [0, 50, 20], [0, 0, 1]]), ValueError, "focal"),
        (dict(K=[[50.0, 0, 300], [0, 50, 20], [0, 0, 1]]), ValueError, "principal point"),
        (dict(K=np.eye(4)), ValueError, "3x3"),
        (dict(objects=["teapot"]), ValueError, "unknown object 'teapot'"),
        (dict(n_train=-1), ValueError, "n_train"),
        (dict(n_train=0, n_test=0), ValueError, "at least 1"),
        (dict(workers=0), ValueError, "workers"),
        (dict(occluders=-1), ValueError, "occluders"),
        (dict(rgb_format="bmp"), ValueError, "rgb_format"),
        (dict(scene={"apparent_size": (0.5, 0.2)}), ValueError, "apparent_size"),
        (dict(scene={"colour": 1}), ValueError, "unknown key 'synth.scene.colour'"),
    ],
)
def test_bad_arguments_are_refused_before_anything_is_written(tmp_path, kwargs, error, match):
    out = tmp_path / "out"
    with pytest.raises(error, match=match):
        generate_dataset(out, **{**TINY, **kwargs})
    assert not out.exists()


def write_obj(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_bad_meshes_are_refused_with_their_name(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(FileNotFoundError, match="missing.obj"):
        generate_dataset(out, meshes=[tmp_path / "missing.obj"], **TINY)
    no_faces = write_obj(tmp_path / "points.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(ValueError, match="points.obj.*no faces"):
        generate_dataset(out, meshes=[no_faces], **TINY)
    flat = write_obj(tmp_path / "dot.obj", "v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n")
    with pytest.raises(ValueError, match="dot.obj.*zero size"):
        generate_dataset(out, meshes=[flat], **TINY)
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\nend_header\n\x00\x01")
    with pytest.raises(ValueError, match="garbage.ply"):
        generate_dataset(out, meshes=[garbage], **TINY)
    assert not out.exists()


def test_a_user_mesh_in_metres_becomes_a_mm_model(tmp_path):
    box = trimesh.creation.box(extents=(0.12, 0.05, 0.08))  # metres
    box.visual.vertex_colors = np.tile([200, 40, 40, 255], (len(box.vertices), 1))
    path = tmp_path / "brick.ply"
    box.export(path)
    model = load_mesh_file(path)
    np.testing.assert_allclose(np.ptp(model.mesh.vertices, axis=0), [120, 50, 80], atol=1e-6)
    np.testing.assert_allclose(model.mesh.colors[0], [200 / 255, 40 / 255, 40 / 255], atol=1e-6)
    out = generate_dataset(tmp_path / "out", meshes=[path], objects=["duck"], **TINY)
    info = read_json(out / "models" / "models_info.json")
    assert abs(info["2"]["diameter"] - np.linalg.norm([120, 50, 80])) < 1e-3
    names = [o["name"] for o in read_json(out / "dataset_info.json")["objects"]]
    assert names == ["duck", "brick"]


def test_default_objects_load_with_realistic_sizes():
    for name in DEFAULT_OBJECTS:
        model = load_object_mesh(name)
        extent = np.ptp(model.mesh.vertices, axis=0).max()
        assert 80 <= extent <= 200, (name, extent)
        assert model.mesh.texture is not None or model.mesh.colors is not None


def test_interrupted_run_leaves_the_last_complete_dataset(tmp_path, monkeypatch):
    from cov2pose.data.synthetic import generator

    original = generator.SceneRenderer.render_image
    calls = {"n": 0}

    def failing(self, rng):
        calls["n"] += 1
        if calls["n"] == 4:  # in the middle of the second scene
            raise KeyboardInterrupt
        return original(self, rng)

    monkeypatch.setattr(generator.SceneRenderer, "render_image", failing)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(out, **{**TINY, "n_train": 6, "images_per_scene": 3})
    assert not out.exists()  # a new folder: left as it was
    monkeypatch.setattr(generator.SceneRenderer, "render_image", original)
    generate_dataset(out, **{**TINY, "n_train": 3, "images_per_scene": 3})
    before = {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    calls["n"] = 0
    monkeypatch.setattr(generator.SceneRenderer, "render_image", failing)
    with pytest.raises(KeyboardInterrupt):  # an interrupted --overwrite: the previous dataset stays whole
        generate_dataset(out, overwrite=True, **{**TINY, "n_train": 6, "images_per_scene": 3})
    assert {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()} == before
    assert sorted(p.name for p in (out / "train_pbr").iterdir()) == ["000000"]
    assert set(read_json(out / "train_pbr" / "000000" / "scene_gt.json")) == {"0", "1", "2"}


def test_cli_writes_a_dataset_and_reports_errors(tmp_path, capsys):
    from cov2pose.cli import main

    out = tmp_path / "cli"
    argv = [
        "synth",
        str(out),
        "--objects",
        "duck",
        "mug",
        "--train",
        "2",
        "--test",
        "1",
        "--width",
        "64",
        "--height",
        "48",
        "--occluders",
        "1",
        "--seed",
        "5",
    ]
    assert main(argv) == 0
    gts = read_json(out / "train_pbr" / "000000" / "scene_gt.json")
    assert len(gts) == 2 and [e["obj_id"] for e in gts["0"]] == [1, 2]
    assert main(argv) == 2  # not empty
    assert "not empty" in capsys.readouterr().err
    assert main(argv + ["--overwrite", "--jpg"]) == 0
    assert (out / "train_pbr" / "000000" / "rgb" / "000000.jpg").is_file()
    assert main(["synth", str(tmp_path / "x"), "--mesh", str(tmp_path / "nope.obj")]) == 2
    assert "nope.obj" in capsys.readouterr().err


def test_a_textured_user_obj_keeps_its_texture(tmp_path):
    import shutil

    import pybullet_data

    source = Path(pybullet_data.getDataPath())
    folder = tmp_path / "my_duck"
    folder.mkdir()
    for name in ("duck.obj", "duck.mtl", "duckCM.png"):
        shutil.copy(source / name, folder / name)
    out = generate_dataset(tmp_path / "out", meshes=[folder / "duck.obj"], **TINY)
    header = (out / "models" / "obj_000001.ply").read_bytes().split(b"end_header")[0].decode()
    assert "comment TextureFile obj_000001.png" in header
    assert (out / "models" / "obj_000001.png").is_file()
    assert read_json(out / "dataset_info.json")["objects"][0]["name"] == "duck"


def test_scene_settings_restrict_views_and_occlusion(tmp_path):
    scene = {"elevation": (60.0, 90.0), "max_target_overlap": 0.0}
    out = generate_dataset(tmp_path / "out", objects=["duck", "mug"], occluders=0, scene=scene, **TINY)
    fractions = []
    for split in ("train_pbr", "test"):
        for scene_dir in (out / split).iterdir():
            for entries in read_json(scene_dir / "scene_gt.json").values():
                for gt in entries:
                    R = np.array(gt["cam_R_m2c"]).reshape(3, 3)
                    # the optical axis (third row of R) points from the camera down onto the object
                    assert np.degrees(np.arcsin(-R[2, 2])) >= 60.0 - 1e-6
            fractions += [
                i["visib_fract"] for e in read_json(scene_dir / "scene_gt_info.json").values() for i in e
            ]
    assert np.mean(fractions) > 0.95
    info = read_json(out / "dataset_info.json")
    assert info["scene"]["occluders"] == 0 and info["scene"]["elevation"] == [60.0, 90.0]


def test_full_masks_equal_each_target_drawn_alone():
    # The generator draws alone only targets whose box meets another instance's box; check the shortcut
    # against drawing every target alone.
    from cov2pose.data.synthetic import SynthSpec
    from cov2pose.data.synthetic.generator import SceneRenderer, resolve_objects
    from cov2pose.render import Instance

    spec = SynthSpec(width=160, height=120, scene={"apparent_size": (0.2, 0.4)})
    K = spec.intrinsics()
    state = SceneRenderer(resolve_objects(None), spec)
    try:
        shortcut_used = 0
        for i in range(12):
            image = state.render_image(np.random.default_rng(i))
            instances = [Instance(f"target{obj_id - 1}", R, t) for obj_id, R, t in image["gts"]]
            alone = [state.renderer.render([inst], K).instance > 0 for inst in instances]
            for full, visib, reference in zip(image["full"], image["visib"], alone, strict=True):
                np.testing.assert_array_equal(full, reference)
                shortcut_used += full is visib
        assert shortcut_used > 0
    finally:
        state.close()


def test_without_depth_and_with_jpeg(tmp_path):
    out = generate_dataset(tmp_path / "out", objects=["duck"], write_depth=False, rgb_format="jpg", **TINY)
    scene = out / "test" / "000000"
    assert not (scene / "depth").exists()
    assert sorted(p.name for p in (scene / "rgb").iterdir()) == ["000000.jpg", "000001.jpg"]


def test_a_worker_that_dies_stops_the_run_instead_of_hanging(tmp_path):
    import multiprocessing
    import os
    import signal
    import threading

    from cov2pose.data.synthetic import generator
    from cov2pose.errors import UserError

    class KillingBar:
        """A progress bar that kills a worker at its first tick (what the OOM killer would do)."""

        def update(self, n):
            for child in multiprocessing.active_children():
                os.kill(child.pid, signal.SIGKILL)

    spec = generator.SynthSpec(**{**{k: v for k, v in TINY.items() if k != "progress"}, "n_train": 8})
    models = generator.resolve_objects(spec.objects, spec.meshes, spec.mesh_units, spec.symmetries)
    jobs = generator._scene_jobs(spec)
    for split, _ in generator.SPLITS:
        (tmp_path / split).mkdir()
    outcome = {}

    def run():
        try:
            generator._run_pool(jobs, tmp_path, (models, spec), 2, KillingBar())
        except UserError as exc:
            outcome["error"] = str(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout=120)
    assert not thread.is_alive(), "the pool waits forever for a dead worker"
    assert "worker process died" in outcome["error"] and str(tmp_path) in outcome["error"]
