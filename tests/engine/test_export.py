"""``cov2pose export``: a .pt2 program that a Python without cov2pose runs to the checkpoint's poses."""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest
import torch

from cov2pose.cli import main
from cov2pose.models.exportable import rectify_eigenvalues, spdnet_traceable
from cov2pose.spd import SPDNet, reeig

# Runs in a fresh interpreter: -I ignores PYTHONPATH, the user site and the working directory, -S skips the
# site-packages' .pth files (the editable install of cov2pose is one); only the folder holding torch is added.
STANDALONE = """
import importlib.util, json, sys
sys.path.append({site!r})
assert importlib.util.find_spec("cov2pose") is None, "cov2pose is importable"
import torch
extra = {{"cov2pose.json": ""}}
program = torch.export.load({program!r}, extra_files=extra).module()
out = {{}}
for name, images in torch.load({images!r}).items():
    with torch.no_grad():
        R, t, valid = program(images)
    out[name] = {{"R": R, "t": t, "valid": valid}}
torch.save(out, {result!r})
print(json.loads(extra["cov2pose.json"])["image_size"])
"""


def _standalone_poses(program: Path, images: dict[str, torch.Tensor], tmp_path: Path) -> dict:
    torch.save(images, tmp_path / "images.pt")
    code = STANDALONE.format(
        site=sysconfig.get_paths()["purelib"],
        program=str(program),
        images=str(tmp_path / "images.pt"),
        result=str(tmp_path / "poses.pt"),
    )
    isolated = tmp_path / "isolated"
    isolated.mkdir()
    done = subprocess.run(
        [sys.executable, "-I", "-S", "-c", code], cwd=isolated, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return torch.load(tmp_path / "poses.pt"), json.loads(done.stdout.strip().splitlines()[-1])


def test_cov2pose_is_hidden_from_the_standalone_process(tmp_path):
    code = STANDALONE.split("import torch")[0].format(site=sysconfig.get_paths()["purelib"])
    hidden = subprocess.run([sys.executable, "-I", "-S", "-c", code], cwd=tmp_path, capture_output=True)
    visible = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True)
    assert hidden.returncode == 0, hidden.stderr
    assert visible.returncode != 0 and b"cov2pose is importable" in visible.stderr


def test_exported_program_gives_the_checkpoints_poses_without_cov2pose(
    untrained_checkpoint, tiny_dataset, tmp_path, capsys
):
    from cov2pose.data.base import read_rgb
    from cov2pose.engine.inference.prediction import PosePredictor

    out = tmp_path / "duck.pt2"
    assert main(["export", str(untrained_checkpoint), "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    paths = sorted((tiny_dataset / "train_pbr").glob("*/rgb/*.png"))[:8]
    pictures = [read_rgb(p) for p in paths]
    images = {f"batch{n}": torch.from_numpy(np.stack(pictures[:n])) for n in (1, 8)}
    poses, image_size = _standalone_poses(out, images, tmp_path)
    assert image_size == [96, 128]

    predictor = PosePredictor(untrained_checkpoint)
    for n in (1, 8):
        R, t, valid = predictor.predict_poses(torch.stack([predictor.to_input(im) for im in pictures[:n]]))
        got = poses[f"batch{n}"]
        assert got["R"].shape == (n, 3, 3) and got["t"].shape == (n, 3)
        np.testing.assert_allclose(got["R"].double().numpy(), R, rtol=0, atol=1e-5)
        np.testing.assert_allclose(got["t"].double().numpy(), t, rtol=1e-5, atol=1e-5)
        assert got["valid"].numpy().tolist() == valid.tolist()


def test_export_refuses_to_overwrite_and_wrong_suffix(untrained_checkpoint, tmp_path, one_line_error):
    existing = tmp_path / "model.pt2"
    existing.write_bytes(b"not ours")
    assert main(["export", str(untrained_checkpoint), "--out", str(existing)]) == 2
    assert "file exists; pass --overwrite" in one_line_error("export")
    assert existing.read_bytes() == b"not ours"
    assert main(["export", str(untrained_checkpoint), "--out", str(tmp_path / "model.onnx")]) == 2
    assert "expected a .pt2 file name" in one_line_error("export")
    assert main(["export", str(untrained_checkpoint), "--out", str(untrained_checkpoint)]) == 2
    assert "expected a .pt2 file name" in one_line_error("export")
    assert not (tmp_path / "model.onnx").exists()


def _spd_with_spectrum(eigenvalues: torch.Tensor, seed: int) -> torch.Tensor:
    n = eigenvalues.shape[-1]
    generator = torch.Generator().manual_seed(seed)
    Q, _ = torch.linalg.qr(
        torch.randn(*eigenvalues.shape[:-1], n, n, generator=generator, dtype=torch.float64)
    )
    return (Q * eigenvalues.unsqueeze(-2)) @ Q.mT


@pytest.mark.parametrize("use_shortcut", [True, False])
def test_rectify_eigenvalues_is_reeig(use_shortcut):
    eps = 1e-2
    spectra = torch.tensor(
        [[1e-5, 3e-3, 0.5, 2.0, 4.0], [0.1, 0.2, 0.3, 0.4, 0.5], [-1.0, 1e-3, 1e-3, 5e-3, 9e-3]],
        dtype=torch.float64,
    )
    x = _spd_with_spectrum(spectra, seed=0)
    expected = _spd_with_spectrum(spectra.clamp_min(eps), seed=0)  # same eigenvectors, clamped spectrum
    got = rectify_eigenvalues(x, eps)
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-12)
    torch.testing.assert_close(got, reeig(x, eps, use_shortcut=use_shortcut), rtol=0, atol=1e-12)
    assert torch.equal(got[1], x[1])  # nothing to lift: exactly the input, as the eager shortcut returns


def test_spdnet_traceable_matches_the_module():
    torch.manual_seed(0)
    net = SPDNet([12, 8, 4], eps=0.05, dtype=torch.float64)
    spectra = torch.logspace(-4, 1, 12, dtype=torch.float64).expand(3, 12)
    x = _spd_with_spectrum(spectra, seed=1)
    torch.testing.assert_close(spdnet_traceable(net, x), net(x), rtol=0, atol=1e-12)
    assert max(layer.last_lifted_fraction for layer in net.reeig_layers) > 0  # the lift was exercised


class _Program:
    """Stands in for an ExportedProgram: ``module()`` is the given callable."""

    def __init__(self, forward):
        self.forward = forward

    def module(self):
        return self.forward


def test_export_check_refuses_a_program_with_other_poses():
    from cov2pose.engine.inference.export import _check_same_poses
    from cov2pose.models import build_model
    from cov2pose.models.exportable import ExportablePoseNetwork

    torch.manual_seed(0)
    model = build_model(
        {"backbone": "efficientnet_lite0", "pretrained": False, "input_size": [64, 96]}
    ).eval()
    network = ExportablePoseNetwork(model, [-100.0, -100.0, 200.0], [200.0, 200.0, 400.0]).eval()
    _check_same_poses(_Program(network), network, model)  # the traceable network is the eager one

    def shifted(images):
        R, t, valid = network(images)
        return R, t + 0.01 * t.norm(dim=-1, keepdim=True), valid  # 1% of |t|: far beyond 1e-5

    with pytest.raises(ValueError, match="poses differ from the checkpoint's"):
        _check_same_poses(_Program(shifted), network, model)
