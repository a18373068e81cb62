"""Checkpoints that load without running code.

A trained pose model is saved as ``*.safetensors``: raw tensors plus its model card
(:class:`~cov2pose.engine.model_card.ModelCard`: the network, the translation normaliser, the object, its
symmetries, the input size, the training config, the camera of the training data) as JSON in the file's
metadata (key ``cov2pose``). The same JSON is written beside it (``*.json``) for people.

Lightning's ``*.ckpt`` files (kept for resuming: optimizer and loop state) are read only through
``torch.load(weights_only=True)``; a file that needs pickled Python objects is refused with
:class:`UnsafeCheckpointError` before anything in it is executed.

Neither format checks its bytes, so both carry a SHA-256 digest of their tensors (names, dtypes, shapes and
bytes; in a ``.ckpt`` those of the weights and the optimizer state) and of their card, written at save and
compared at load: a flipped bit, in the weights or in the card, is refused with
:class:`CorruptCheckpointError`. A file of card version 1 carries a digest of its tensors only
(``cov2pose_sha256``), one written before digests existed none: both still load, the latter with one
warning that it cannot be verified.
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
from cov2pose.engine.model_card import CARD_VERSION, ModelCard

METADATA_KEY = "cov2pose"
DIGEST_KEY = "cov2pose_card_sha256"  # safetensors metadata key / .ckpt dict key: digest of tensors + card
TENSOR_DIGEST_KEY = "cov2pose_sha256"  # card version 1: the digest of the tensors only
BEST_NAME = "best.safetensors"
LAST_NAME = "last.safetensors"


class UnsafeCheckpointError(ValueError):
    """The checkpoint holds pickled Python objects (code), which cov2pose refuses to load."""


class CorruptCheckpointError(ValueError):
    """The checkpoint's tensors do not match the digest stored when it was written."""


def tensor_digest(tensors: Mapping[str, torch.Tensor], card_text: str | None = None) -> str:
    """SHA-256 (hex) of named tensors: every name, dtype, shape and the raw bytes, in name order; then the
    card's JSON text, when given."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        tensor = tensors[name].detach().to("cpu").contiguous()
        digest.update(json.dumps([name, str(tensor.dtype), list(tensor.shape)]).encode())
        # an ndarray is a buffer; numpy's stubs declare its __buffer__ for Python >= 3.12 only
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy())  # type: ignore[arg-type]
    if card_text is not None:
        digest.update(card_text.encode())
    return digest.hexdigest()


def card_text(card: Mapping[str, Any]) -> str:
    """The JSON text of a card dict that the digest covers (sorted keys, no NaN)."""
    return json.dumps(card, sort_keys=True, allow_nan=False)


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


def lightning_checkpoint_digest(checkpoint: Mapping[str, Any], with_card: bool = True) -> str:
    """The digest of a Lightning checkpoint dict: its weights, optimizer state and (``with_card``) card."""
    tensors = _tensors_of({k: checkpoint[k] for k in ("state_dict", "optimizer_states") if k in checkpoint})
    card = checkpoint.get(METADATA_KEY)
    return tensor_digest(tensors, card_text(card) if with_card and card is not None else None)


_WARNED_UNVERIFIED: set[str] = set()


def verify_digest(path: Path, stored: Mapping[str, Any], version: int, compute) -> None:
    """Refuse ``path`` if ``compute(with_card)`` differs from the digest in ``stored`` (the safetensors
    metadata or the .ckpt dict); ``version``: its card's. A version 1 file may carry a digest of its
    tensors only, or none (one warning)."""
    if DIGEST_KEY in stored:
        expected, with_card = stored[DIGEST_KEY], True
    elif version >= 2:
        raise CorruptCheckpointError(
            f"{path}: a version {version} model card without its SHA-256 digest: the file was altered; "
            "use another copy"
        )
    elif TENSOR_DIGEST_KEY in stored:
        expected, with_card = stored[TENSOR_DIGEST_KEY], False
    else:
        if str(path) not in _WARNED_UNVERIFIED:
            _WARNED_UNVERIFIED.add(str(path))
            warnings.warn(
                f"{path}: no SHA-256 digest of its tensors (written before cov2pose stored one); "
                "its weights load unverified",
                stacklevel=3,
            )
        return
    found = compute(with_card)
    if found != expected:
        what = "tensors and model card" if with_card else "tensors"
        raise CorruptCheckpointError(
            f"{path}: the {what} do not match the SHA-256 digest stored when the file was written "
            f"(stored {str(expected)[:16]}..., found {found[:16]}...): the file is corrupted; "
            "use another copy"
        )


def save_pose_model(path: str | Path, model: torch.nn.Module, card: ModelCard) -> Path:
    """Write ``model``'s weights and its ``card`` to ``path`` (safetensors) and ``path`` with .json.

    The write goes to a temporary name first, so an interrupted save never replaces a good file with a
    truncated one.
    """
    from safetensors.torch import save_file

    path = Path(path)
    card_dict = card.to_dict()
    text = card_text(card_dict)
    # safetensors refuses shared storage and non-contiguous views: store independent copies
    tensors = {k: v.detach().to("cpu").contiguous().clone() for k, v in model.state_dict().items()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={METADATA_KEY: text, DIGEST_KEY: tensor_digest(tensors, text)})
    write_text_atomic(path.with_suffix(".json"), json.dumps(card_dict, indent=2, sort_keys=True) + "\n")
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


def read_card(path: str | Path) -> ModelCard:
    """The model card of a cov2pose checkpoint (``.safetensors`` or Lightning ``.ckpt``), checked; no
    weights are read (nor verified: :func:`load_state_dict` does that)."""
    path = resolve_checkpoint(path)
    return ModelCard.from_dict(_raw_card(path)[0], str(path))


def _raw_card(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the card as stored, the mapping that holds its digest) of a checkpoint file."""
    if path.suffix == ".safetensors":
        stored = _safetensors_metadata(path)
        raw = stored.get(METADATA_KEY)
        if raw is None:
            raise ValueError(f"{path}: safetensors file without cov2pose metadata (key {METADATA_KEY!r})")
        try:
            card = json.loads(raw)
        except ValueError as exc:
            raise ValueError(f"{path}: checkpoint metadata is not valid JSON ({exc})") from None
        return card, stored
    stored = safe_torch_load(path)
    card = stored.get(METADATA_KEY)
    if not isinstance(card, Mapping):
        raise ValueError(f"{path}: a torch checkpoint without cov2pose metadata (key {METADATA_KEY!r})")
    return dict(card), stored


def _card_version(card: Mapping[str, Any]) -> int:
    version = card.get("version", 1)
    return version if isinstance(version, int) else CARD_VERSION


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
    path = Path(path)
    if path.suffix == ".safetensors":
        raise ValueError(
            f"{path}: a .safetensors model holds weights only, not the optimizer and loop state a run "
            "resumes from; resume from the run's checkpoints/last.ckpt (trainer.resume=auto)"
        )
    ckpt = safe_torch_load(path)
    version = _card_version(ckpt.get(METADATA_KEY) or {})
    verify_digest(path, ckpt, version, lambda with_card: lightning_checkpoint_digest(ckpt, with_card))
    return ckpt


def load_state_dict(path: str | Path) -> tuple[dict[str, torch.Tensor], ModelCard]:
    """(state dict of the pose network, model card) from a ``.safetensors`` model or a Lightning ``.ckpt``,
    both checked against the file's digest."""
    path = resolve_checkpoint(path)
    raw, stored = _raw_card(path)
    card = ModelCard.from_dict(raw, str(path))
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        try:
            state = load_file(str(path), device="cpu")
        except Exception as exc:  # safetensors raises its own error types for truncated data
            raise ValueError(f"{path}: not a readable safetensors file ({exc})") from exc
        text = stored[METADATA_KEY]
        compute = lambda with_card: tensor_digest(state, text if with_card else None)  # noqa: E731
        verify_digest(path, stored, _card_version(raw), compute)
        return state, card
    ckpt = load_lightning_checkpoint(path)
    lightning_state = ckpt.get("state_dict")
    if not isinstance(lightning_state, Mapping):
        raise ValueError(f"{path}: Lightning checkpoint without a state_dict")
    prefix = "model."
    return {k[len(prefix) :]: v for k, v in lightning_state.items() if k.startswith(prefix)}, card


def load_pose_model(path: str | Path, map_location: str | torch.device = "cpu"):
    """(Cov2Pose network in eval mode, model card) from a checkpoint file or run directory.

    The network is rebuilt from the card's model config with ``pretrained=False`` (the checkpoint holds
    every weight), so loading needs no network access and no pretrained-weight file.
    """
    from cov2pose.models import ModelConfig, build_model

    state, card = load_state_dict(path)
    config = ModelConfig.from_dict(card.model_config, source=f"{resolve_checkpoint(path)}: model_config")
    model = build_model(config.without_downloads())
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ValueError(
            f"{resolve_checkpoint(path)}: weights do not fit the network of its config "
            f"(missing {sorted(missing)[:5]}, unexpected {sorted(unexpected)[:5]})"
        )
    model.to(map_location).eval()
    return model, card
