"""Checkpoints that load without running code.

A trained pose model is saved as ``*.safetensors``: raw tensors plus one JSON document in the file's
metadata (key ``cov2pose``) holding what is needed to use the model on its own: the config, the translation
normaliser, the object id, the camera K and image size of the training data, the input size, the dataset
name and the object's diameter and symmetry. The same JSON is written beside it (``*.json``) for people.

Lightning's ``*.ckpt`` files (kept for resuming: optimizer and loop state) are read only through
``torch.load(weights_only=True)``; a file that needs pickled Python objects is refused with
:class:`UnsafeCheckpointError` before anything in it is executed.

Neither format checks its bytes, so both carry a SHA-256 digest of their tensors (names, dtypes, shapes and
bytes; in a ``.ckpt`` those of the weights and the optimizer state), written at save and compared at load: a
flipped bit is refused with :class:`CorruptCheckpointError`. A file written before the digest existed still
loads, with one warning that its weights cannot be verified.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from cov2pose._files import atomic_path, write_text_atomic

FORMAT = "cov2pose-model"
FORMAT_VERSION = 1
METADATA_KEY = "cov2pose"
DIGEST_KEY = "cov2pose_sha256"  # safetensors metadata key / .ckpt dict key of the tensors' digest
BEST_NAME = "best.safetensors"
LAST_NAME = "last.safetensors"


class UnsafeCheckpointError(ValueError):
    """The checkpoint holds pickled Python objects (code), which cov2pose refuses to load."""


class CorruptCheckpointError(ValueError):
    """The checkpoint's tensors do not match the digest stored when it was written."""


def tensor_digest(tensors: Mapping[str, torch.Tensor]) -> str:
    """SHA-256 (hex) of named tensors: every name, dtype, shape and the raw bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name].detach().to("cpu").contiguous()
        digest.update(json.dumps([name, str(tensor.dtype), list(tensor.shape)]).encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy())
    return digest.hexdigest()


def _tensors_of(obj: Any, prefix: str = "") -> dict[str, torch.Tensor]:
    """Every tensor inside nested dicts / lists, keyed by its path (``optimizer_states/0/state/3/...``)."""
    if isinstance(obj, torch.Tensor):
        return {prefix: obj}
    items = (
        obj.items() if isinstance(obj, Mapping) else enumerate(obj) if isinstance(obj, (list, tuple)) else ()
    )
    found: dict[str, torch.Tensor] = {}
    for key, value in items:
        found.update(_tensors_of(value, f"{prefix}/{key}" if prefix else str(key)))
    return found


def lightning_checkpoint_digest(checkpoint: Mapping[str, Any]) -> str:
    """The digest of a Lightning checkpoint dict: its weights and optimizer state."""
    return tensor_digest(
        _tensors_of({k: checkpoint[k] for k in ("state_dict", "optimizer_states") if k in checkpoint})
    )


_WARNED_UNVERIFIED: set[str] = set()


def verify_digest(path: Path, stored: str | None, compute) -> None:
    """Refuse ``path`` if ``compute()`` differs from the ``stored`` digest; warn once if there is none."""
    if stored is None:
        if str(path) not in _WARNED_UNVERIFIED:
            _WARNED_UNVERIFIED.add(str(path))
            warnings.warn(
                f"{path}: no SHA-256 digest of its tensors (written before cov2pose stored one); "
                "its weights load unverified",
                stacklevel=3,
            )
        return
    found = compute()
    if found != stored:
        raise CorruptCheckpointError(
            f"{path}: the tensors do not match the SHA-256 digest stored when the file was written "
            f"(stored {stored[:16]}..., found {found[:16]}...): the file is corrupted; use another copy"
        )


def save_pose_model(path: str | Path, model: torch.nn.Module, metadata: Mapping[str, Any]) -> Path:
    """Write ``model``'s weights and ``metadata`` to ``path`` (safetensors) and ``path`` with .json.

    The write goes to a temporary name first, so an interrupted save never replaces a good file with a
    truncated one.
    """
    from safetensors.torch import save_file

    path = Path(path)
    meta = {"format": FORMAT, "version": FORMAT_VERSION, **metadata}
    text = json.dumps(meta, sort_keys=True, allow_nan=False)
    # safetensors refuses shared storage and non-contiguous views: store independent copies
    tensors = {k: v.detach().to("cpu").contiguous().clone() for k, v in model.state_dict().items()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={METADATA_KEY: text, DIGEST_KEY: tensor_digest(tensors)})
    write_text_atomic(path.with_suffix(".json"), json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return path


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or a run directory (its ``best.safetensors``, else ``last.safetensors``)."""
    path = Path(path)
    if path.is_dir():
        for name in (BEST_NAME, LAST_NAME):
            if (path / name).is_file():
                return path / name
        raise FileNotFoundError(f"{path}: a run directory without {BEST_NAME} or {LAST_NAME}")
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    return path


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The JSON metadata of a cov2pose checkpoint (``.safetensors`` or Lightning ``.ckpt``); no weights."""
    path = resolve_checkpoint(path)
    if path.suffix == ".safetensors":
        raw = _safetensors_metadata(path).get(METADATA_KEY)
        if raw is None:
            raise ValueError(f"{path}: safetensors file without cov2pose metadata (key {METADATA_KEY!r})")
        meta = json.loads(raw)
    else:
        meta = safe_torch_load(path).get(METADATA_KEY)
        if not isinstance(meta, Mapping):
            raise ValueError(f"{path}: a torch checkpoint without cov2pose metadata (key {METADATA_KEY!r})")
        meta = dict(meta)
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: metadata format {meta.get('format')!r}, expected {FORMAT!r}")
    return meta


def _safetensors_metadata(path: Path) -> dict[str, str]:
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            return dict(f.metadata() or {})
    except Exception as exc:  # safetensors raises its own error types for a bad header
        raise ValueError(f"{path}: not a readable safetensors file ({exc})") from exc


def safe_torch_load(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """``torch.load`` of tensors and plain containers only; pickled code raises UnsafeCheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        obj = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()
        reason = next(
            (line for line in first if "GLOBAL" in line or "Unsupported" in line), first[0] if first else ""
        )
        reason = reason.split(". Please use")[0].strip()
        raise UnsafeCheckpointError(
            f"{path}: refused to load: the file contains pickled Python objects, which can run arbitrary "
            "code "
            f"when loaded ({reason.strip()}). cov2pose reads only tensors and plain data: use a "
            f".safetensors model or a checkpoint written by cov2pose."
        ) from None
    except (RuntimeError, EOFError, OSError) as exc:
        raise ValueError(f"{path}: not a readable torch checkpoint ({exc})") from exc
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: expected a checkpoint dict, got {type(obj).__name__}")
    return obj


def load_lightning_checkpoint(path: str | Path) -> dict[str, Any]:
    """A Lightning ``.ckpt`` loaded safely (:func:`safe_torch_load`) and checked against its digest."""
    ckpt = safe_torch_load(path)
    verify_digest(Path(path), ckpt.get(DIGEST_KEY), lambda: lightning_checkpoint_digest(ckpt))
    return ckpt


def load_state_dict(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """(state dict of the pose network, metadata) from a ``.safetensors`` model or a Lightning ``.ckpt``."""
    path = resolve_checkpoint(path)
    meta = read_metadata(path)
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        try:
            state = load_file(str(path), device="cpu")
        except Exception as exc:  # safetensors raises its own error types for truncated data
            raise ValueError(f"{path}: not a readable safetensors file ({exc})") from exc
        verify_digest(path, _safetensors_metadata(path).get(DIGEST_KEY), lambda: tensor_digest(state))
        return state, meta
    ckpt = load_lightning_checkpoint(path)
    state = ckpt.get("state_dict")
    if not isinstance(state, Mapping):
        raise ValueError(f"{path}: Lightning checkpoint without a state_dict")
    prefix = "model."
    return {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}, meta


def load_pose_model(path: str | Path, map_location: str | torch.device = "cpu"):
    """(Cov2Pose network in eval mode, metadata) from a checkpoint file or run directory.

    The network is rebuilt from the config in the metadata with ``pretrained=False`` (the checkpoint holds
    every weight), so loading needs no network access and no pretrained-weight file.
    """
    from cov2pose.models import ModelConfig, build_model

    state, meta = load_state_dict(path)
    config = ModelConfig.from_dict(meta["model_config"], source=f"{resolve_checkpoint(path)}: model_config")
    model = build_model(config.without_downloads())
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ValueError(
            f"{resolve_checkpoint(path)}: weights do not fit the network of its config "
            f"(missing {sorted(missing)[:5]}, unexpected {sorted(unexpected)[:5]})"
        )
    model.to(map_location).eval()
    return model, meta
