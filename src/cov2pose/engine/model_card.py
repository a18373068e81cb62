"""The model card: what a checkpoint's weights are, in one frozen, versioned record.

Every cov2pose checkpoint (``*.safetensors`` in its metadata, Lightning ``*.ckpt`` under the key
``cov2pose``) carries one card as JSON. :func:`cov2pose.engine.checkpoint.save_pose_model` writes it and
:func:`cov2pose.engine.checkpoint.read_card` reads and checks it; readers use its attributes, never string
keys. The training config is kept as the plain dict it was (``training_config``), so that a change of the
config classes never breaks an old card; what a reader needs is a field of its own.

Versions: 1 (cov2pose 0.2, an untyped dict: the same facts, the training config under ``config`` and the
symmetries inside ``model_info``) is mapped on load; 2 is this card.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from typing import Any

FORMAT = "cov2pose-model"
CARD_VERSION = 2
READABLE_VERSIONS = (1, 2)


@dataclasses.dataclass(frozen=True)
class ModelCard:
    """One trained network of one object, as plain JSON types.

    obj_id: the object; model_config: the network (``ModelConfig.to_dict()``); normalizer: the translation
    normaliser (``TranslationNormalizer.to_dict()``); input_size: (H, W) of the network input;
    symmetries: ``{"discrete": [...], "axis": [3] or None}`` or None; model_info: diameter, symmetric,
    box of the object (models_info.json); training_config: the whole config it was trained with;
    dataset / dataset_kind: its data; K (3 x 3) and image_size (H, W): the training camera;
    train_size / val_size: split sizes; epoch / global_step / metrics: the training state at export.
    """

    obj_id: int
    model_config: dict[str, Any]
    normalizer: dict[str, Any]
    input_size: tuple[int, int]
    training_config: dict[str, Any] = dataclasses.field(default_factory=dict)
    model_info: dict[str, Any] = dataclasses.field(default_factory=dict)
    symmetries: dict[str, Any] | None = None
    dataset: str | None = None
    dataset_kind: str = "bop"
    K: tuple[tuple[float, ...], ...] | None = None
    image_size: tuple[int, int] | None = None
    train_size: int | None = None
    val_size: int | None = None
    epoch: int = 0
    global_step: int = 0
    metrics: dict[str, float] = dataclasses.field(default_factory=dict)
    version: int = CARD_VERSION

    @property
    def diameter(self) -> float | None:
        return self.model_info.get("diameter")

    @property
    def symmetric(self) -> bool:
        return bool(self.model_info.get("symmetric", False))

    @property
    def box(self) -> dict[str, float] | None:
        return self.model_info.get("box") or None

    def translation_normalizer(self):
        from cov2pose.pose import TranslationNormalizer

        return TranslationNormalizer.from_dict(self.normalizer)

    def to_dict(self) -> dict[str, Any]:
        """The card as JSON types (tuples as lists), with ``format`` naming what it is."""
        return {"format": FORMAT, **json.loads(json.dumps(dataclasses.asdict(self), allow_nan=False))}

    @classmethod
    def from_dict(cls, data: Any, source: str) -> ModelCard:
        """The card of ``data`` (either version), checked; ValueError naming ``source`` and what is wrong."""
        if not isinstance(data, Mapping):
            raise ValueError(
                f"{source}: checkpoint metadata is {type(data).__name__}, expected a JSON object"
            )
        if data.get("format") != FORMAT:
            raise ValueError(f"{source}: metadata format {data.get('format')!r}, expected {FORMAT!r}")
        version = data.get("version", 1)
        if version not in READABLE_VERSIONS:
            raise ValueError(
                f"{source}: model card version {version!r}; this cov2pose reads versions "
                f"{', '.join(map(str, READABLE_VERSIONS))} (a newer cov2pose wrote it: upgrade cov2pose)"
            )
        fields = dict(data) if version == CARD_VERSION else _from_version_1(data)
        fields.pop("format")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(fields) - known)
        if unknown:
            raise ValueError(f"{source}: unknown model card keys {unknown} (version {version})")
        missing = sorted(f.name for f in dataclasses.fields(cls) if _required(f) and f.name not in fields)
        if missing:
            raise ValueError(f"{source}: checkpoint metadata without {', '.join(missing)} (model card)")
        card = cls(**fields)
        _check(card, source)
        return dataclasses.replace(card, **_as_tuples(card))


def _required(field: dataclasses.Field) -> bool:
    return field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING


def _from_version_1(data: Mapping[str, Any]) -> dict[str, Any]:
    """Version 1 (an untyped dict) as version 2 fields: same facts, two of them moved; keys that version 2
    does not know (written by older releases, read by nothing) are left out."""
    known = {f.name for f in dataclasses.fields(ModelCard)} | {"format"}
    fields = {k: v for k, v in data.items() if k in known}
    info = dict(fields.get("model_info") or {})
    fields.update(
        version=CARD_VERSION,
        training_config=data.get("config") or {},
        symmetries=info.pop("symmetries", None),
        model_info=info,
    )
    return fields


def _check(card: ModelCard, source: str) -> None:
    """One line per wrong field: its type and what is expected."""

    def fail(name: str, expected: str) -> ValueError:
        value = getattr(card, name)
        return ValueError(f"{source}: model card {name}={value!r:.80}; expected {expected}")

    if isinstance(card.obj_id, bool) or not isinstance(card.obj_id, int) or card.obj_id < 0:
        raise fail("obj_id", "a non-negative integer")
    for name in ("model_config", "normalizer", "training_config", "model_info", "metrics"):
        if not isinstance(getattr(card, name), Mapping):
            raise fail(name, "a JSON object")
    if card.symmetries is not None and not isinstance(card.symmetries, Mapping):
        raise fail("symmetries", "a JSON object or null")
    for name in ("input_size", "image_size"):
        value = getattr(card, name)
        if (value is not None or name == "input_size") and not _positive_ints(value, 2):
            raise fail(name, "[height, width], two positive integers")
    if card.K is not None and not (
        isinstance(card.K, (list, tuple)) and len(card.K) == 3 and all(_numbers(row, 3) for row in card.K)
    ):
        raise fail("K", "a 3 x 3 matrix of numbers")
    try:
        card.translation_normalizer()
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{source}: model card normalizer: {exc}") from None


def _positive_ints(value: Any, count: int) -> bool:
    return (
        isinstance(value, (list, tuple))
        and len(value) == count
        and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    )


def _numbers(value: Any, count: int) -> bool:
    return (
        isinstance(value, (list, tuple))
        and len(value) == count
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    )


def _as_tuples(card: ModelCard) -> dict[str, Any]:
    """The sized fields as tuples (JSON gives lists), so that cards compare equal after a round trip."""
    return {
        "input_size": tuple(card.input_size),
        "image_size": None if card.image_size is None else tuple(card.image_size),
        "K": None if card.K is None else tuple(tuple(float(x) for x in row) for row in card.K),
    }
