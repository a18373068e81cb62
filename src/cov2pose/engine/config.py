"""Experiment configs: one typed description, YAML files over its defaults, dotted command-line overrides.

A :class:`Config` has the sections ``data``, ``model``, ``loss``, ``optim``, ``trainer``, ``synth`` and
``demo`` (plus ``name`` and ``seed``); each section is a frozen pydantic model (:mod:`cov2pose._typed_config`)
whose defaults are the paper's settings (section 5.3, supplementary A) and whose annotations state what each
key takes. Each YAML in ``cov2pose/configs`` states what differs from the defaults; ``extends: lmo`` at its
top starts from another config (a shipped one, or a file beside it). ``key.sub=value`` overrides on the
command line are parsed as YAML scalars (``trainer.max_epochs=3``, ``model.pool_to=[8,8]``,
``model.weights=null``). Unknown keys are errors naming the closest valid one, so a typo never silently
falls back to a default. docs/CONFIG.md lists every key (``python -m cov2pose.engine.config_docs``).

Adding a key: an annotated field with its default and docstring in its section.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, get_args

import yaml
from pydantic import AfterValidator, BeforeValidator, Field, Strict, field_validator, model_validator

from cov2pose._typed_config import (
    Expect,
    Fraction,
    Name,
    Names,
    Section,
    check_dotted_key,
    check_keys,
    merge,
    set_dotted,
)
from cov2pose.data.synthetic.spec import SynthSettings, SynthSpec
from cov2pose.models.config import ModelConfig
from cov2pose.models.heads import OWN_LOSSES
from cov2pose.pose import LOSSES
from cov2pose.spd.optim import STIEFEL_METHODS

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DatasetKind = Literal["bop", "cambridge", "speedplus"]
Schedule = Literal["plateau", "cosine"]
StiefelMethod = Literal[STIEFEL_METHODS]  # type: ignore[valid-type]
# loss.kind names a registered loss that is not a head's own (ablation C's log-tangent loss and the Euler
# head's loss come with their heads: models.heads.OWN_LOSSES)
LOSS_KINDS = tuple(kind for kind in LOSSES if kind not in OWN_LOSSES.values())
LossKind = Literal[LOSS_KINDS]  # type: ignore[valid-type]
DATASET_KINDS, SCHEDULES = get_args(DatasetKind), get_args(Schedule)
PositiveInt = Annotated[int, Field(ge=1)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
OpenFraction = Annotated[float, Field(gt=0.0, lt=1.0)]


def _no_repeats(ids: tuple[int, ...]) -> tuple[int, ...]:
    if len(set(ids)) != len(ids):
        raise ValueError("repeated object id")
    return ids


ObjectIds = Annotated[
    tuple[Annotated[int, Field(ge=0)], ...],
    Strict(False),
    Field(min_length=1),
    BeforeValidator(lambda v: [v] if isinstance(v, int) and not isinstance(v, bool) else v),
    AfterValidator(_no_repeats),
    Expect("a non-empty list of object ids (one model each), non-negative integers"),
]


class DataConfig(Section):
    """Which dataset, object and splits; how the 90/10 split and the loaders are made."""

    prefix: ClassVar[str] = "data"

    kind: DatasetKind = "bop"
    """The dataset's layout: a BOP dataset, Cambridge Landmarks or SPEED+."""
    name: Name = "lm"
    """BOP dataset name (symmetric-object lists, report layout), or a free label."""
    root: Name | None = None
    """The dataset folder."""
    objects: ObjectIds = (1,)
    """One model per object id; Cambridge/SPEED+ use a single pseudo-object."""
    train_splits: Annotated[
        Names, Field(min_length=1), Expect("a non-empty list of splits to train on (e.g. [train_pbr])")
    ] = ("train",)
    test_split: Name = "test"
    scene: Name | None = None
    """Cambridge scene folder."""
    targets_only: bool = True
    """Restrict the test split to test_targets_bop19.json."""
    val_fraction: OpenFraction = 0.1
    """Share of the training images held out for validation (a seeded split)."""
    min_visib_fract: Fraction = 0.1
    """Training instances less visible than this are skipped."""
    max_train_images: PositiveInt | None = None
    """Cap for quick runs (after the seeded split)."""
    augment: bool = True
    """Photometric augmentation of the training images."""
    cache_features: bool = False
    """Frozen backbone (prefix) only: run it once per image, train on features."""
    cache_dir: Name | None = None
    """Where cached features go; null: trainer.out_dir/feature_cache."""
    cache_batch_size: PositiveInt = 2
    """Images per forward pass of the frozen prefix when caching: its early, high-resolution activations
    stay in the CPU's caches at a small batch (2-core sandbox, Lite0 at 256 x 192: 2.3-3x the images/s of a
    batch of 32; benchmarks/bench_feature_cache.py)."""
    num_workers: Annotated[int, Field(ge=0)] = 0
    eval_points: PositiveInt = 2000
    """Model points used for ADD(-S) during validation (evaluation uses all)."""


class ModelSection(ModelConfig):
    """The ``model`` section: the network (:class:`~cov2pose.models.ModelConfig`) and one engine option."""

    trainable_stages: Annotated[int, Field(ge=0)] | None = None
    """Train only the last k backbone stages (EfficientNet-style timm backbones); null: the whole backbone
    trains (or none, with freeze_backbone)."""

    @model_validator(mode="after")
    def _stages_or_frozen(self) -> ModelSection:
        if self.trainable_stages is not None and self.freeze_backbone:
            raise ValueError(
                "model.trainable_stages and model.freeze_backbone=true contradict each other; set one"
            )
        return self

    def network(self) -> ModelConfig:
        """What ``cov2pose.models.build_model`` takes: this section without the engine's option."""
        return ModelConfig(**{name: getattr(self, name) for name in ModelConfig.model_fields})


class LossConfig(Section):
    """What the network is trained on."""

    prefix: ClassVar[str] = "loss"

    kind: LossKind = "pose"
    """"pose" (eq. 10, or the head's own loss: ablation C, the Euler variant), "symmetric" (eq. 10 with the
    rotation error taken up to the object's symmetries from models_info.json, GDR-Net style: the symmetry
    pilot) or "points" (ADD-S-style point matching over the model points, over the diameter: the pilot's
    other loss; ADD for an object without symmetries)."""
    weight: NonNegative = 1e-3
    """Lambda of the orthonormality regulariser (eq. 10)."""
    translation_weight: NonNegative = 1.0
    """Factor of eq. 10's translation term ("pose", "symmetric", the Euler head's; 1 in the paper; refused
    with the point loss and ablation C's log-tangent loss, which have none): the rotation term is in radians,
    the translation in units of the training split's range per axis, so this sets their exchange rate
    (docs/RECIPE.md, section 1: on the benchmark the translation is what fails ADD(-S))."""


class OptimConfig(Section):
    """MixedOptimizer (Adam for Euclidean, Riemannian steps for Stiefel weights) and the schedule."""

    prefix: ClassVar[str] = "optim"

    lr: NonNegative = 1e-4
    """Adam, Euclidean parameters."""
    stiefel_lr: NonNegative = 1e-2
    """Riemannian step + QR retraction, BiMap weights."""
    stiefel_method: StiefelMethod = "sgd"
    """"sgd": W <- qf(W - stiefel_lr G_T), a plain Riemannian gradient step (the paper); "adam": Riemannian
    Adam, each step about stiefel_lr long in Frobenius norm whatever the gradient's scale, so that a gradient
    spike cannot throw the frame (docs/RECIPE.md, section 6, round 5: at the demo's budget a tighter seed
    spread than "sgd" but a lower mean)."""
    weight_decay: NonNegative = 0.0
    schedule: Schedule = "plateau"
    """"plateau": ReduceLROnPlateau on the validation loss (the paper); "cosine": a linear warm-up over
    warmup_fraction of the steps, then a cosine decay to zero by the last step (decays in any budget)."""
    plateau_factor: OpenFraction = 0.5
    """The plateau schedule's factor."""
    plateau_patience: Annotated[int, Field(ge=0)] = 4
    """The plateau schedule's patience, in epochs."""
    warmup_fraction: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.03
    """The cosine schedule's warm-up, a share of the steps."""
    gradient_clip_val: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None
    """Clip the total gradient norm to this (null: no clipping). The Riemannian step is a plain gradient
    step, so this also caps how far one step moves the BiMaps; train/grad_norm_max shows the spikes."""


# Lightning reads an int as a number of batches and a float as a share of them; 0 of either trains or
# validates nothing, and the run would end with no best checkpoint (issue 19, defect 10)
BatchLimit = Annotated[
    Annotated[int, Field(ge=1)] | Annotated[float, Field(gt=0.0, le=1.0)],
    Expect("an integer >= 1 (batches) or a number in (0, 1] (a share of the batches)"),
]


class TrainerConfig(Section):
    """The Lightning Trainer and the run folder."""

    prefix: ClassVar[str] = "trainer"

    out_dir: Name = "runs/cov2pose"
    """The run folder (one subfolder per object)."""
    max_epochs: PositiveInt = 30
    max_steps: Annotated[int, Field(ge=-1), Expect("-1 (no limit) or an integer >= 1")] = -1
    batch_size: PositiveInt = 8
    accelerator: Name = "auto"
    devices: Annotated[int | Name, Expect("a count >= 1, 'auto' or -1 (all)")] = 1
    """A count, "auto" or -1 (all)."""
    num_nodes: PositiveInt = 1
    strategy: Name = "auto"
    precision: str | int = "32-true"
    """E.g. "16-mixed" / "bf16-mixed" on a GPU; the SPD head keeps head_dtype."""
    deterministic: bool = True
    log_every_n_steps: PositiveInt = 10
    limit_train_batches: BatchLimit | None = None
    """Train on this many batches per epoch (an integer) or this share of them (a float); null: all."""
    limit_val_batches: BatchLimit | None = None
    """Validate on this many batches (an integer) or this share of them (a float); null: all."""
    progress_bar: bool = True
    resume: Annotated[Name | None, BeforeValidator(lambda v: None if v in (False, "") else v)] = None
    """null | "auto" (this run's last.ckpt) | path to a .ckpt."""

    @field_validator("max_steps")
    @classmethod
    def _no_zero_steps(cls, steps: int) -> int:
        if steps == 0:
            raise ValueError("expected -1 (no limit) or an integer >= 1")
        return steps

    @field_validator("devices")
    @classmethod
    def _device_count(cls, devices: int | str) -> int | str:
        if devices not in ("auto", -1) and (not isinstance(devices, int) or devices < 1):
            raise ValueError("expected a count >= 1, 'auto' or -1 (all)")
        return devices


class SynthConfig(SynthSettings):
    """The synthetic dataset ``cov2pose demo`` renders (:class:`~cov2pose.data.synthetic.SynthSpec`'s
    settings; the seed is the config's ``seed``) and how many processes render it."""

    workers: PositiveInt = 1
    """Parallel rendering processes; the files are the same for any number."""

    def spec(self, seed: int) -> SynthSpec:
        """The dataset these settings and ``seed`` describe."""
        settings = {name: getattr(self, name) for name in SynthSettings.model_fields}
        return SynthSpec(**settings, seed=seed)


class SecondStageConfig(Section):
    """A second model per object, trained on object-centred crops and tested on crops around the first
    (whole-image) model's estimates: `cov2pose demo` and `cov2pose benchmark` with ``enabled: true``
    (configs/benchmark.yaml ships it on; docs/RECIPE.md, section 7b), and `cov2pose two-stage CONFIG` on any
    BOP dataset (always on there). The first model is the detector: each test box is the projected model at
    its estimated pose (`cov2pose boxes`); the training crops are around the ground-truth boxes. results.csv
    and metrics.json then hold the second stage's poses and scores."""

    prefix: ClassVar[str] = "demo.second_stage"

    enabled: bool = False
    size: Annotated[int, Field(ge=8)] = 224
    """The crops' side in pixels, and the second model's input size."""
    jitter: Annotated[float, Field(ge=0.0, le=0.5)] = 0.15
    """The training boxes' centres move by up to this share of the box (a detector's box is off centre)."""
    box_scale: Annotated[float, Field(ge=1.0, allow_inf_nan=False)] = 1.5
    """Crop side over the median training box side (sets the virtual camera's one focal length)."""
    overrides: Annotated[
        tuple[Annotated[str, Field(pattern="=")], ...],
        Strict(False),
        Expect("a list of KEY=VALUE overrides"),
    ] = ()
    """Overrides of the second model's training after the first's (e.g. trainer.max_epochs=4)."""
    first_stage_overrides: Annotated[
        tuple[Annotated[str, Field(pattern="=")], ...],
        Strict(False),
        Expect("a list of KEY=VALUE overrides"),
    ] = ()
    """Overrides of the first (whole-image) model's training when the second stage is on, before the
    command line's: how the two stages share the budget (e.g. trainer.max_epochs=3). `cov2pose train`
    and a single stage do not read them."""


class DemoConfig(Section):
    prefix: ClassVar[str] = "demo"

    quick: Annotated[
        tuple[Annotated[str, Field(pattern="=")], ...],
        Strict(False),
        Expect("a list of KEY=VALUE overrides"),
    ] = ()
    """Overrides applied by `cov2pose demo --quick` (and `cov2pose benchmark --quick`)."""
    second_stage: SecondStageConfig = SecondStageConfig()


class Config(Section):
    """A whole experiment; ``load_config`` reads one, ``to_dict`` writes it back."""

    name: Name = "cov2pose"
    """The experiment's name."""
    seed: Annotated[int, Field(ge=0)] = 0
    """Seeds the split, the initial weights, the training order and the synthetic dataset."""
    data: DataConfig = DataConfig()
    model: ModelSection = ModelSection()
    loss: LossConfig = LossConfig()
    optim: OptimConfig = OptimConfig()
    trainer: TrainerConfig = TrainerConfig()
    synth: SynthConfig = SynthConfig()
    demo: DemoConfig = DemoConfig()

    @model_validator(mode="after")
    def _sections_agree(self) -> Config:
        if (
            self.data.cache_features
            and not self.model.freeze_backbone
            and self.model.trainable_stages is None
        ):
            raise ValueError(
                "data.cache_features=true needs model.freeze_backbone=true or model.trainable_stages: cached "
                "features of a backbone that trains would go stale"
            )
        if self.loss.kind != "pose" and self.model.head in OWN_LOSSES:
            raise ValueError(
                f"loss.kind={self.loss.kind!r} needs a head that decodes the 6D rotation; "
                f"model.head={self.model.head!r} trains on its own loss (use loss.kind=pose)"
            )
        if self.loss.translation_weight != 1.0 and (
            self.loss.kind == "points" or OWN_LOSSES.get(self.model.head) == "log_tangent"
        ):
            raise ValueError(
                f"loss.translation_weight={self.loss.translation_weight:g} weighs eq. 10's translation term, "
                f"which loss.kind={self.loss.kind!r} with model.head={self.model.head!r} does not have"
            )
        if self.loss.kind != "pose" and self.data.kind != "bop":
            raise ValueError(f"loss.kind={self.loss.kind!r} needs object models (data.kind=bop)")
        return self


# ---------------------------------------------------------------- the paper's variants

# The paper's ablations (Tables 4 and 5) and variants (supplementary C), each the overrides of one config
# that make it: the one source of `cov2pose ablate`'s paper study and of the shipped lmo_* configs. Heads
# with their own loss (C, Euler) take the plain eq.-10 family; the others keep the base config's loss. C's
# log-tangent loss has no translation term to weigh, so it resets a base config's translation weight.
PAPER_VARIANTS: dict[str, tuple[str, ...]] = {
    "full": (),
    "A_euclidean_mlp": ("model.head=mlp",),
    "B_channel_covariance": ("model.head=channel_spd",),
    "C_log_tangent_loss": ("model.head=log_tangent", "loss.kind=pose", "loss.translation_weight=1"),
    "euler_spd3": ("model.head=euler_spd", "loss.kind=pose"),
    "gap_mlp": ("model.head=gap_mlp",),
    "no_reeig": ("model.reeig=false",),
}
# shipped config name -> variant, each over lmo.yaml (the paper's LM-O setting), into runs/NAME
VARIANT_CONFIGS: dict[str, str] = {
    "lmo_mlp_head": "A_euclidean_mlp",
    "lmo_channel_spd": "B_channel_covariance",
    "lmo_log_tangent": "C_log_tangent_loss",
    "lmo_euler_spd": "euler_spd3",
    "lmo_gap_mlp": "gap_mlp",
    "lmo_no_reeig": "no_reeig",
}


def variant_overrides(name: str) -> tuple[str, ...]:
    """What makes shipped variant config ``name`` (``"lmo_gap_mlp"``) from lmo.yaml."""
    return (f"name={name}", f"trainer.out_dir=runs/{name}", *PAPER_VARIANTS[VARIANT_CONFIGS[name]])


# ---------------------------------------------------------------- files and overrides


def config_names() -> list[str]:
    """Names of the configs shipped with the package (``lm``, ``lmo``, ``demo``, ``lmo_gap_mlp``, ...)."""
    return sorted([*(p.stem for p in CONFIG_DIR.glob("*.yaml")), *VARIANT_CONFIGS])


def read_named_config(
    path_or_name: str | Path, folder: Path | None = None, _seen: tuple[Path, ...] = ()
) -> dict[str, Any]:
    """The data of a YAML file (see ``resolve_config_path``) or of a shipped variant (``lmo_gap_mlp``)."""
    try:
        path = resolve_config_path(path_or_name, folder)
    except FileNotFoundError:
        name = Path(path_or_name).name.removesuffix(".yaml")
        if name not in VARIANT_CONFIGS:
            raise
        return _with_overrides(read_config_file(CONFIG_DIR / "lmo.yaml"), variant_overrides(name))
    if path.resolve() in _seen:
        raise ValueError(f"config {_seen[-1]}: extends {str(path_or_name)!r} in a circle")
    return read_config_file(path, _seen)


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
        loaded = _coerce(load_yaml(path.read_bytes().decode("utf-8")) or {})
    except UnicodeDecodeError as exc:
        raise ValueError(f"config {path}: not UTF-8 text (byte {exc.start}); save it as UTF-8") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"config {path}: not valid YAML: {_first_line(exc)}") from None
    except ValueError as exc:  # refused by the loader
        raise ValueError(f"config {path}: {exc}") from None
    if not isinstance(loaded, Mapping):
        raise ValueError(f"config {path}: expected a mapping of sections at the top level")
    loaded = dict(loaded)
    parent = loaded.pop("extends", None)
    check_keys(Config, loaded, source=str(path))  # an unknown key is named with the file it is in
    if parent is None:
        return loaded
    if not isinstance(parent, str):
        raise ValueError(f"config {path}: extends={parent!r}: expected the name or path of one config")
    return merge(read_named_config(parent, path.parent, (*_seen, path.resolve())), loaded)


# A config has a few hundred values; aliases that expand to more are a "billion laughs" (issue 19, defect
# 19), which every walk over the loaded values (merge, overrides, validation) would expand in memory.
MAX_YAML_VALUES = 10_000


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses a document whose aliases expand to over MAX_YAML_VALUES values."""

    def compose_document(self) -> yaml.Node | None:
        node = super().compose_document()
        if node is not None:
            _expanded_size(node, {}, set())
        return node


def _expanded_size(node: yaml.Node, sizes: dict[int, int], open_nodes: set[int]) -> int:
    """The number of values ``node`` stands for once every alias is written out (memoised by node)."""
    if id(node) in sizes:
        return sizes[id(node)]
    if id(node) in open_nodes:
        raise ValueError("an alias refers to a value that holds it (a recursive alias)")
    open_nodes.add(id(node))
    if isinstance(node, yaml.MappingNode):
        children = [child for pair in node.value for child in pair]
    else:
        children = node.value if isinstance(node, yaml.SequenceNode) else []
    size = 1 + sum(_expanded_size(child, sizes, open_nodes) for child in children)
    if size > MAX_YAML_VALUES:
        raise ValueError(f"its aliases expand to over {MAX_YAML_VALUES} values; write the values out")
    open_nodes.discard(id(node))
    sizes[id(node)] = size
    return size


def load_yaml(text: str) -> Any:
    """``yaml.safe_load`` with alias expansion bounded (ValueError beyond MAX_YAML_VALUES values)."""
    return yaml.load(text, Loader=_BoundedLoader)  # noqa: S506 (a SafeLoader)


def _first_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def load_config(path_or_name: str | Path | None = None, overrides: Iterable[str] = ()) -> Config:
    """The defaults, updated by the YAML file (if any), then by ``key.sub=value`` overrides; checked."""
    data = {} if path_or_name is None else read_named_config(path_or_name)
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
            value = _coerce(load_yaml(raw)) if raw.strip() else None
        except (yaml.YAMLError, ValueError) as exc:
            raise ValueError(f"override {item!r}: value is not valid YAML: {_first_line(exc)}") from None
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
