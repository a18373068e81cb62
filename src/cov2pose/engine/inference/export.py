"""``cov2pose export``: a trained checkpoint as a standalone ``torch.export`` program (``.pt2``).

The program is :class:`cov2pose.models.exportable.ExportablePoseNetwork` traced with a dynamic batch size:

    program = torch.export.load("duck.pt2").module()      # plain torch; cov2pose is not needed
    R, t, valid = program(images)   # images: uint8 RGB (B, H, W, 3) at the training camera's size
                                    # R (B, 3, 3), t (B, 3) float32 in the training data's unit (BOP: mm),
                                    # valid (B,) bool (False: a degenerate output, the pose is no estimate)

The file also carries ``cov2pose.json`` (read it with ``torch.export.load(path, extra_files={"cov2pose.json":
""})``): the input layout, the image size, the camera K, the object id and unit the poses refer to.

Before the file is written, the traced program is run beside the eager checkpoint on random images and must
give the same poses (``EXPORT_TOLERANCE``); anything else is an error, not a file.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import torch

from cov2pose.engine.model_card import ModelCard

EXPORT_SUFFIX = ".pt2"
METADATA_NAME = "cov2pose.json"
EXPORT_TOLERANCE = 1e-5  # on R entries, and on t relative to max(1, |t|)
MAX_BATCH = 4096  # the dynamic batch dimension's upper bound (torch.export needs one to reason with)


def export_checkpoint(checkpoint: str | Path, out: str | Path, *, overwrite: bool = False) -> dict[str, Any]:
    """Write ``out`` (``.pt2``) from ``checkpoint`` (file or run directory); returns the program's card.

    ``out`` must not be the checkpoint nor lie beside it with a checkpoint suffix; an existing ``out`` is
    replaced only with ``overwrite``. The write is atomic: a failed export leaves no file.
    """
    from cov2pose._files import atomic_path, check_output_file
    from cov2pose.engine.checkpoint import load_pose_model, resolve_checkpoint

    out = Path(out)
    if out.suffix.lower() != EXPORT_SUFFIX:
        raise ValueError(f"--out {out}: expected a {EXPORT_SUFFIX} file name (a torch.export program)")
    source = resolve_checkpoint(checkpoint)
    check_output_file(
        out, [checkpoint, source], overwrite=overwrite, input_suffixes=(".safetensors", ".ckpt")
    )
    model, card = load_pose_model(source)
    model.requires_grad_(False)  # the program's outputs then carry no autograd history
    network = _exportable(model, card)
    program = _trace(network)
    _check_same_poses(program, network, model, card.translation_normalizer())
    program_info = program_card(network, card, source)
    with atomic_path(out) as tmp, open(tmp, "wb") as handle, warnings.catch_warnings():
        # torch's archive writer warns about weights that share storage (a view's base), all on the CPU here
        warnings.filterwarnings("ignore", message="No complete tensor found in the group")
        torch.export.save(program, handle, extra_files={METADATA_NAME: json.dumps(program_info, indent=2)})
    return program_info


def _exportable(model, card: ModelCard):
    from cov2pose.models.exportable import ExportablePoseNetwork

    normalizer = card.translation_normalizer()
    image_size = card.image_size or card.input_size
    network = ExportablePoseNetwork(model, normalizer.t_min.tolist(), normalizer.t_range.tolist(), image_size)
    return network.eval()


def example_images(network, batch: int, seed: int = 0) -> torch.Tensor:
    """Random uint8 images (batch, H, W, 3) of the size ``network`` takes."""
    generator = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (batch, *network.image_size, 3), dtype=torch.uint8, generator=generator)


@torch.no_grad()
def _trace(network) -> torch.export.ExportedProgram:
    batch = torch.export.Dim("batch", min=1, max=MAX_BATCH)
    try:
        return torch.export.export(network, (example_images(network, 2),), dynamic_shapes=({0: batch},))
    except Exception as exc:  # torch.export raises many types; the message says what could not be traced
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"export: torch.export could not trace this network ({first})") from exc


def eager_poses(network, model, images: torch.Tensor, normalizer=None) -> tuple[torch.Tensor, torch.Tensor]:
    """The eager checkpoint's R (B, 3, 3) and t (B, 3) (float64, the data's unit) on uint8 images, through
    the one inference path (:class:`~cov2pose.engine.inference.prediction.PosePredictor`) on the program's own
    preprocessing; ``normalizer``: the checkpoint's (default: the one ``network`` carries)."""
    from cov2pose.engine.inference.prediction import PosePredictor
    from cov2pose.pose import TranslationNormalizer

    if normalizer is None:
        normalizer = TranslationNormalizer(network.t_min.cpu().numpy(), network.t_range.cpu().numpy())
    poses = PosePredictor.of_network(model, normalizer).predict_poses(network.preprocess(images))
    return torch.from_numpy(poses.R), torch.from_numpy(poses.t)


@torch.no_grad()
def _check_same_poses(program, network, model, normalizer=None) -> None:
    images = example_images(network, 3, seed=1)
    R, t, _ = program.module()(images)
    R_ref, t_ref = eager_poses(network, model, images, normalizer)
    error = max(pose_difference(R, t, R_ref, t_ref))
    if not error <= EXPORT_TOLERANCE:
        raise ValueError(
            f"export: the traced program's poses differ from the checkpoint's by {error:.3g} "
            f"(tolerance {EXPORT_TOLERANCE:g}); nothing was written"
        )


def pose_difference(R, t, R_ref, t_ref) -> tuple[float, float]:
    """(max |R - R_ref|, max |t - t_ref| / max(1, |t_ref|)) over a batch of poses."""
    R, t, R_ref, t_ref = (torch.as_tensor(x, dtype=torch.float64) for x in (R, t, R_ref, t_ref))
    scale = torch.linalg.vector_norm(t_ref, dim=-1, keepdim=True).clamp_min(1.0)
    return float((R - R_ref).abs().max()), float(((t - t_ref).abs() / scale).max())


def program_card(network, card: ModelCard, source: Path) -> dict[str, Any]:
    """What a user of the ``.pt2`` file needs besides the graph (stored in it as ``cov2pose.json``)."""
    height, width = network.image_size
    return {
        "format": "cov2pose-exported-program",
        "format_version": 1,
        "source_checkpoint": source.name,
        "input": f"uint8 RGB images (B, {height}, {width}, 3), channels last, values 0..255, any batch size",
        "image_size": [height, width],
        "network_input_size": list(network.input_size),
        "outputs": {
            "R": "float32 (B, 3, 3) rotation, model to camera, acting on column vectors",
            "t": "float32 (B, 3) translation in the unit of the training data's poses (BOP: millimetres)",
            "valid": "bool (B,): False where the output was degenerate (the pose is a fallback, no estimate)",
        },
        "K": [list(row) for row in card.K] if card.K else None,
        "obj_id": card.obj_id,
        "dataset": card.dataset,
        "model_info": card.model_info,
        "torch_version": torch.__version__,
    }
