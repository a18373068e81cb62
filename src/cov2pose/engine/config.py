"""Experiment configs: one typed description, YAML files over its defaults, dotted command-line overrides.

A :class:`Config` has the sections ``data``, ``model``, ``loss``, ``optim``, ``trainer``, ``synth`` and
``demo`` (plus ``name`` and ``seed``); each section is a frozen dataclass whose defaults are the paper's
settings (section 5.3, supplementary A) and whose ``__post_init__`` checks its keys. Each YAML in
``cov2pose/configs`` states what differs from the defaults; ``extends: lmo`` at its top starts from another
config (a shipped one, or a file beside it). ``key.sub=value`` overrides on the command line are parsed as
YAML scalars (``trainer.max_epochs=3``, ``model.pool_to=[8,8]``, ``model.weights=null``). Unknown keys are
errors naming the closest valid one, so a typo never silently falls back to a default.

Adding a key: a field with its default in its section, and its check in that section's ``__post_init__``.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cov2pose._typed_config import (
    Section,
    check_bool,
    check_choice,
    check_dotted_key,
    check_int,
    check_ints,
    check_keys,
    check_number,
    check_str,
    check_strs,
    merge,
    normalise,
    set_dotted,
    suggest,
)
from cov2pose.models.config import ModelConfig

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DATASET_KINDS = ("bop", "cambridge", "speedplus")
SCHEDULES = ("plateau", "cosine")
LOSS_KINDS = ("pose", "symmetric", "points")
# heads whose loss is their own (ablation C trains on the log-tangent space; the Euler variant has no 6D)
OWN_LOSS_HEADS = ("log_tangent", "euler_spd")


@dataclass(frozen=True)
class DataConfig(Section):
    """Which dataset, object and splits; how the 90/10 split and the loaders are made."""

    kind: str = "bop"  # bop | cambridge | speedplus
    name: str = "lm"  # BOP dataset name (symmetric-object lists, report layout), or a free label
    root: str | None = None
    objects: tuple[int, ...] = (1,)  # one model per object id; Cambridge/SPEED+ use a single pseudo-object
    train_splits: tuple[str, ...] = ("train",)
    test_split: str = "test"
    scene: str | None = None  # Cambridge scene folder
    targets_only: bool = True  # restrict the test split to test_targets_bop19.json
    val_fraction: float = 0.1
    min_visib_fract: float = 0.1
    max_train_images: int | None = None  # cap for quick runs (after the seeded split)
    augment: bool = True
    cache_features: bool = False  # frozen backbone (prefix) only: run it once per image, train on features
    cache_dir: str | None = None  # where cached features go; null: trainer.out_dir/feature_cache
    num_workers: int = 0
    eval_points: int = 2000  # model points used for ADD(-S) during validation (evaluation uses all)

    def __post_init__(self) -> None:
        check_choice("data.kind", self.kind, DATASET_KINDS)
        normalise(
            self,
            name=check_str("data.name", self.name),
            root=check_str("data.root", self.root, optional=True),
            objects=_object_ids(self.objects),
            train_splits=check_strs(
                "data.train_splits",
                self.train_splits,
                what="a non-empty list of splits to train on (e.g. [train_pbr])",
            ),
            test_split=check_str("data.test_split", self.test_split),
            scene=check_str("data.scene", self.scene, optional=True),
            cache_dir=check_str("data.cache_dir", self.cache_dir, optional=True),
            val_fraction=check_number(
                "data.val_fraction", self.val_fraction, 0.0, 1.0, open_low=True, open_high=True
            ),
            min_visib_fract=check_number("data.min_visib_fract", self.min_visib_fract, 0.0, 1.0),
        )
        for key in ("targets_only", "augment", "cache_features"):
            check_bool(f"data.{key}", getattr(self, key))
        check_int("data.max_train_images", self.max_train_images, 1, optional=True)
        check_int("data.num_workers", self.num_workers, 0)
        check_int("data.eval_points", self.eval_points, 1)


def _object_ids(objects: Any) -> tuple[int, ...]:
    if isinstance(objects, int) and not isinstance(objects, bool):
        objects = [objects]
    if not isinstance(objects, (list, tuple)) or not objects:
        raise ValueError(
            f"data.objects={objects!r}: expected a non-empty list of object ids (one model each)"
        )
    ids = check_ints("data.objects", objects, minimum=0, what="object ids, non-negative integers")
    if len(set(ids)) != len(ids):
        raise ValueError(f"data.objects={objects!r}: repeated object id")
    return ids


@dataclass(frozen=True)
class ModelSection(ModelConfig):
    """The ``model`` section: the network (:class:`~cov2pose.models.ModelConfig`) and one engine option."""

    # train only the last k backbone stages (EfficientNet-style timm backbones); None: the whole backbone
    # trains (or none, with freeze_backbone)
    trainable_stages: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int("model.trainable_stages", self.trainable_stages, 0, optional=True)
        if self.trainable_stages is not None and self.freeze_backbone:
            raise ValueError(
                "model.trainable_stages and model.freeze_backbone=true contradict each other; set one"
            )

    def network(self) -> ModelConfig:
        """What ``cov2pose.models.build_model`` takes: this section without the engine's option."""
        return ModelConfig(**{name: getattr(self, name) for name in ModelConfig.__dataclass_fields__})


@dataclass(frozen=True)
class LossConfig(Section):
    """What the network is trained on. ``kind``: "pose" (eq. 10, or the head's own loss: ablation C, the
    Euler variant), "symmetric" (eq. 10 with the rotation error taken up to the object's symmetries from
    ``models_info.json``, GDR-Net style: the symmetry pilot) or "points" (ADD-S-style point matching over
    the model points, over the diameter: the pilot's other loss; ADD for an object without symmetries)."""

    kind: str = "pose"
    weight: float = 1e-3  # lambda of the orthonormality regulariser (eq. 10)

    def __post_init__(self) -> None:
        check_choice("loss.kind", self.kind, LOSS_KINDS)
        normalise(self, weight=check_number("loss.weight", self.weight, 0.0))


@dataclass(frozen=True)
class OptimConfig(Section):
    """MixedOptimizer (Adam for Euclidean, Riemannian steps for Stiefel weights) and the plateau schedule."""

    lr: float = 1e-4  # Adam, Euclidean parameters
    stiefel_lr: float = 1e-2  # Riemannian step + QR retraction, BiMap weights
    weight_decay: float = 0.0
    # "plateau": ReduceLROnPlateau on the validation loss (the paper); "cosine": a linear warm-up over
    # warmup_fraction of the steps, then a cosine decay to zero by the last step (decays in any budget)
    schedule: str = "plateau"
    plateau_factor: float = 0.5
    plateau_patience: int = 4
    warmup_fraction: float = 0.03
    gradient_clip_val: float | None = None

    def __post_init__(self) -> None:
        normalise(
            self,
            lr=check_number("optim.lr", self.lr, 0.0),
            stiefel_lr=check_number("optim.stiefel_lr", self.stiefel_lr, 0.0),
            weight_decay=check_number("optim.weight_decay", self.weight_decay, 0.0),
            plateau_factor=check_number(
                "optim.plateau_factor", self.plateau_factor, 0.0, 1.0, open_low=True, open_high=True
            ),
            warmup_fraction=check_number(
                "optim.warmup_fraction", self.warmup_fraction, 0.0, 1.0, open_high=True
            ),
            gradient_clip_val=check_number(
                "optim.gradient_clip_val", self.gradient_clip_val, 0.0, open_low=True, optional=True
            ),
        )
        check_int("optim.plateau_patience", self.plateau_patience, 0)
        check_choice("optim.schedule", self.schedule, SCHEDULES)


@dataclass(frozen=True)
class TrainerConfig(Section):
    """The Lightning Trainer and the run folder."""

    out_dir: str = "runs/cov2pose"
    max_epochs: int = 30
    max_steps: int = -1
    batch_size: int = 8
    accelerator: str = "auto"
    devices: int | str = 1  # a count, "auto" or -1 (all)
    num_nodes: int = 1
    strategy: str = "auto"
    precision: str | int = "32-true"  # e.g. "16-mixed" / "bf16-mixed" on a GPU; the SPD head keeps head_dtype
    deterministic: bool = True
    log_every_n_steps: int = 10
    limit_train_batches: int | float | None = None
    limit_val_batches: int | float | None = None
    progress_bar: bool = True
    resume: str | None = None  # null | "auto" (this run's last.ckpt) | path to a .ckpt

    def __post_init__(self) -> None:
        for key in ("max_epochs", "batch_size", "num_nodes", "log_every_n_steps"):
            check_int(f"trainer.{key}", getattr(self, key), 1)
        if self.devices not in ("auto", -1):
            check_int("trainer.devices", self.devices, 1)
        if self.max_steps != -1:
            check_int("trainer.max_steps", self.max_steps, 1)
        for key in ("limit_train_batches", "limit_val_batches"):
            check_number(f"trainer.{key}", getattr(self, key), 0.0, optional=True)
        for key in ("deterministic", "progress_bar"):
            check_bool(f"trainer.{key}", getattr(self, key))
        resume = None if self.resume in (None, False, "") else self.resume
        normalise(
            self,
            out_dir=check_str("trainer.out_dir", self.out_dir),
            accelerator=check_str("trainer.accelerator", self.accelerator),
            strategy=check_str("trainer.strategy", self.strategy),
            resume=check_str("trainer.resume", resume, optional=True),
        )


@dataclass(frozen=True)
class SynthConfig(Section):
    """The synthetic dataset ``cov2pose demo`` renders (see ``cov2pose.data.synthetic.SynthSpec``)."""

    objects: tuple[str, ...] | None = None  # catalogue object names; None: the generator's default set
    meshes: tuple[str, ...] = ()  # mesh files of your own objects (obj ids follow the catalogue objects)
    symmetries: dict[str, str] = field(default_factory=dict)  # name -> "none", "continuous:z", ...
    rgb_format: str = "png"  # png | jpg
    n_train: int = 500
    n_test: int = 100
    width: int = 640
    height: int = 480
    occluders: int = 2
    workers: int = 1
    scene: dict[str, Any] = field(default_factory=dict)  # SceneConfig fields: elevation, inplane, ...

    def __post_init__(self) -> None:
        from cov2pose.data.synthetic.layout import SceneConfig

        for key, minimum in (("n_train", 0), ("n_test", 0), ("width", 1), ("height", 1), ("occluders", 0)):
            check_int(f"synth.{key}", getattr(self, key), minimum)
        check_int("synth.workers", self.workers, 1)
        objects = (
            None if self.objects is None else check_strs("synth.objects", self.objects, allow_empty=True)
        )
        meshes = check_strs("synth.meshes", self.meshes, allow_empty=True)
        check_choice("synth.rgb_format", self.rgb_format, ("png", "jpg"))
        if not isinstance(self.symmetries, Mapping) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in self.symmetries.items()
        ):
            raise ValueError(
                f"synth.symmetries={self.symmetries!r}: expected a mapping of object name -> statement"
            )
        if not isinstance(self.scene, Mapping):
            raise ValueError(f"synth.scene={self.scene!r}: expected a mapping of SceneConfig settings")
        known = SceneConfig.__dataclass_fields__
        for key in self.scene:
            if key not in known:
                raise ValueError(f"synth.scene: unknown key {key!r}{suggest(key, known)}")
        SceneConfig(**self.scene)  # checks the values
        normalise(
            self, objects=objects, meshes=meshes, symmetries=dict(self.symmetries), scene=dict(self.scene)
        )


@dataclass(frozen=True)
class DemoConfig(Section):
    quick: tuple[str, ...] = ()  # overrides applied by `cov2pose demo --quick`

    def __post_init__(self) -> None:
        quick = tuple(self.quick) if isinstance(self.quick, (list, tuple)) else self.quick
        if not isinstance(quick, tuple) or not all(isinstance(q, str) and "=" in q for q in quick):
            raise ValueError(f"demo.quick={self.quick!r}: expected a list of KEY=VALUE overrides")
        normalise(self, quick=quick)


@dataclass(frozen=True)
class Config(Section):
    """A whole experiment; ``load_config`` reads one, ``to_dict`` writes it back."""

    name: str = "cov2pose"
    seed: int = 0
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelSection = field(default_factory=ModelSection)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    synth: SynthConfig = field(default_factory=SynthConfig)
    demo: DemoConfig = field(default_factory=DemoConfig)

    def __post_init__(self) -> None:
        check_str("name", self.name)
        check_int("seed", self.seed, 0)
        if (
            self.data.cache_features
            and not self.model.freeze_backbone
            and self.model.trainable_stages is None
        ):
            raise ValueError(
                "data.cache_features=true needs model.freeze_backbone=true or model.trainable_stages: cached "
                "features of a backbone that trains would go stale"
            )
        if self.loss.kind != "pose" and self.model.head in OWN_LOSS_HEADS:
            raise ValueError(
                f"loss.kind={self.loss.kind!r} needs a head that decodes the 6D rotation; "
                f"model.head={self.model.head!r} trains on its own loss (use loss.kind=pose)"
            )
        if self.loss.kind != "pose" and self.data.kind != "bop":
            raise ValueError(f"loss.kind={self.loss.kind!r} needs object models (data.kind=bop)")


# ---------------------------------------------------------------- files and overrides


def config_names() -> list[str]:
    """Names of the configs shipped with the package (``lm``, ``lmo``, ``demo``, ...)."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def resolve_config_path(path_or_name: str | Path, folder: Path | None = None) -> Path:
    """A YAML path (relative to ``folder`` if given), or the name of a shipped config (``"lm"``,
    ``"configs/lm.yaml"``)."""
    path = Path(path_or_name)
    candidates = [path] if folder is None else [folder / path, folder / f"{path}.yaml"]
    candidates += [CONFIG_DIR / path.name, CONFIG_DIR / f"{path.name}.yaml"]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"config {str(path_or_name)!r} not found: expected a YAML file or one of the shipped configs "
        f"{config_names()}"
    )


def read_config_file(path: Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A YAML config as a nested dict, its ``extends`` (and theirs) merged under it; keys are checked."""
    try:
        loaded = _coerce(yaml.safe_load(path.read_text()) or {})
    except yaml.YAMLError as exc:
        raise ValueError(f"config {path}: not valid YAML: {exc}") from exc
    if not isinstance(loaded, Mapping):
        raise ValueError(f"config {path}: expected a mapping of sections at the top level")
    loaded = dict(loaded)
    parent = loaded.pop("extends", None)
    check_keys(Config, loaded, source=str(path))  # an unknown key is named with the file it is in
    if parent is None:
        return loaded
    if not isinstance(parent, str):
        raise ValueError(f"config {path}: extends={parent!r}: expected the name or path of one config")
    parent_path = resolve_config_path(parent, folder=path.parent).resolve()
    if parent_path in _seen or parent_path == path.resolve():
        raise ValueError(f"config {path}: extends {parent!r} in a circle ({' -> '.join(map(str, _seen))})")
    return merge(read_config_file(parent_path, (*_seen, path.resolve())), loaded)


def load_config(path_or_name: str | Path | None = None, overrides: Iterable[str] = ()) -> Config:
    """The defaults, updated by the YAML file (if any), then by ``key.sub=value`` overrides; checked."""
    data = {} if path_or_name is None else read_config_file(resolve_config_path(path_or_name))
    return Config.from_dict(_with_overrides(data, overrides), source="config")


def apply_overrides(cfg: Config, overrides: Iterable[str]) -> Config:
    """A new config: ``cfg`` with ``section.key=value`` strings applied (values parsed as YAML)."""
    return Config.from_dict(_with_overrides(cfg.to_dict(), overrides), source="config")


def _with_overrides(data: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    data = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r}: expected KEY=VALUE, e.g. trainer.max_epochs=3")
        dotted, raw = item.split("=", 1)
        try:
            value = _coerce(yaml.safe_load(raw)) if raw.strip() else None
        except yaml.YAMLError as exc:
            raise ValueError(f"override {item!r}: value is not valid YAML: {exc}") from exc
        keys = dotted.strip().split(".")
        problem = check_dotted_key(Config, keys)
        if problem:
            raise ValueError(f"override {item!r}: {problem}")
        set_dotted(data, keys, value)
    return data


_SCIENTIFIC = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)[eE][+-]?\d+$")


def _coerce(value: Any) -> Any:
    """YAML 1.1 reads ``1e-4`` (no dot) as a string; read such strings as the numbers they mean."""
    if isinstance(value, str) and _SCIENTIFIC.match(value.strip()):
        return float(value)
    if isinstance(value, list):
        return [_coerce(v) for v in value]
    if isinstance(value, dict):
        return {k: _coerce(v) for k, v in value.items()}
    return value


def dump_config(cfg: Config) -> str:
    """The config as YAML text, in section order."""
    return yaml.safe_dump(cfg.to_dict(), sort_keys=False)
