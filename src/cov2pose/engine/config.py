"""Experiment configs: YAML files over built-in defaults, with dotted command-line overrides.

A config is a plain nested dict with the sections ``data``, ``model``, ``loss``, ``optim`` and ``trainer``
(plus ``seed`` and ``name``). The defaults below are the paper's settings (section 5.3, supplementary A);
each YAML in ``cov2pose/configs`` states what differs for its dataset, and ``key.sub=value`` overrides on the
command line are parsed as YAML scalars (``trainer.max_epochs=3``, ``model.pool_to=[8,8]``,
``model.weights=null``). Unknown keys are errors, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import copy
import difflib
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"

DATASET_KINDS = ("bop", "cambridge", "speedplus")
# sections whose keys are not fixed here (they are checked by the code that reads them)
FREE_FORM = {"synth.scene"}

DEFAULTS: dict[str, Any] = {
    "name": "cov2pose",
    "seed": 0,
    "data": {
        "kind": "bop",  # bop | cambridge | speedplus
        "name": "lm",  # BOP dataset name (symmetric-object lists, report layout), or a free label
        "root": None,
        "objects": [1],  # one model per object id; Cambridge/SPEED+ use a single pseudo-object
        "train_splits": ["train"],
        "test_split": "test",
        "scene": None,  # Cambridge scene folder
        "targets_only": True,  # restrict the test split to test_targets_bop19.json
        "val_fraction": 0.1,
        "min_visib_fract": 0.1,
        "max_train_images": None,  # cap for quick runs (after the seeded split)
        "augment": True,
        "cache_features": False,  # frozen backbone only: run it once per image and train the head on features
        "num_workers": 0,
        "eval_points": 2000,  # model points used for ADD(-S) during validation (evaluation uses all)
    },
    "model": {
        "backbone": "tf_efficientnet_b6",
        "pretrained": True,
        "weights": None,
        "input_size": [528, 528],
        "head": "spd",
        "spd_dims": None,  # null: automatic, N -> ... -> 4 over 4 BiMap+ReEig layers
        "pool_to": None,
        "reeig_eps": 1.0e-4,
        "head_dtype": "float64",  # the SPD head's precision (covariance + BiMap/ReEig + Cholesky decode)
        "freeze_backbone": False,
        "channels_last": True,
        "cov_normalize": None,  # null | "trace"
        "mlp_hidden": 256,  # hidden width of the mlp / gap_mlp ablation heads
        # engine option, not part of the network: train only the last k backbone stages (EfficientNet-style
        # timm backbones); null = the whole backbone trains (or none with freeze_backbone)
        "trainable_stages": None,
    },
    "loss": {"weight": 1.0e-3},  # lambda of the orthonormality regulariser (eq. 10)
    "optim": {
        "lr": 1.0e-4,
        "stiefel_lr": 1.0e-2,
        "weight_decay": 0.0,
        "plateau_factor": 0.5,
        "plateau_patience": 4,
        "gradient_clip_val": None,
    },
    "trainer": {
        "out_dir": "runs/cov2pose",
        "max_epochs": 30,
        "max_steps": -1,
        "batch_size": 8,
        "accelerator": "auto",
        "devices": 1,
        "num_nodes": 1,
        "strategy": "auto",
        "precision": "32-true",  # e.g. "16-mixed" / "bf16-mixed" on a GPU; the SPD head stays in head_dtype
        "deterministic": True,
        "log_every_n_steps": 10,
        "limit_train_batches": None,
        "limit_val_batches": None,
        "progress_bar": True,
        "resume": None,  # null | "auto" (this run's last.ckpt) | path to a .ckpt
    },
    # the synthetic dataset `cov2pose demo` renders (cov2pose.data.synthetic.generate_dataset arguments)
    "synth": {
        "objects": None,  # default object names; null = the generator's default set
        "n_train": 500,
        "n_test": 100,
        "width": 640,
        "height": 480,
        "occluders": 2,
        "workers": 1,
        "scene": {},  # SceneConfig fields: elevation, inplane, apparent_size, ...
    },
    "demo": {"quick": []},  # overrides applied by `cov2pose demo --quick`
}


def config_names() -> list[str]:
    """Names of the configs shipped with the package (``lm``, ``lmo``, ``demo``, ...)."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def resolve_config_path(path_or_name: str | Path) -> Path:
    """A YAML path, or the name of a shipped config (``"lm"``, ``"configs/lm.yaml"``)."""
    path = Path(path_or_name)
    if path.is_file():
        return path
    for candidate in (CONFIG_DIR / path.name, CONFIG_DIR / f"{path.name}.yaml"):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"config {str(path_or_name)!r} not found: expected a YAML file or one of the shipped configs "
        f"{config_names()}"
    )


def load_config(path_or_name: str | Path | None = None, overrides: Iterable[str] = ()) -> dict[str, Any]:
    """The defaults, updated by the YAML file (if any), then by ``key.sub=value`` overrides; validated."""
    cfg = copy.deepcopy(DEFAULTS)
    if path_or_name is not None:
        path = resolve_config_path(path_or_name)
        try:
            loaded = _coerce(yaml.safe_load(path.read_text()) or {})
        except yaml.YAMLError as exc:
            raise ValueError(f"config {path}: not valid YAML: {exc}") from exc
        if not isinstance(loaded, Mapping):
            raise ValueError(f"config {path}: expected a mapping of sections at the top level")
        merge_config(cfg, loaded, source=str(path))
    apply_overrides(cfg, overrides)
    validate_config(cfg)
    return cfg


def merge_config(
    base: dict[str, Any], update: Mapping[str, Any], source: str = "config", _prefix: str = ""
) -> None:
    """Recursively write ``update`` into ``base`` in place; a key that ``base`` lacks is an error."""
    for key, value in update.items():
        dotted = f"{_prefix}{key}"
        if key not in base:
            raise ValueError(f"{source}: unknown key {dotted!r}{_suggest(key, base)}")
        if f"{_prefix}{key}" in FREE_FORM:
            if not isinstance(value, Mapping):
                raise ValueError(f"{source}: {dotted!r} must be a mapping, got {value!r}")
            base[key] = dict(value)
        elif isinstance(base[key], dict):
            if not isinstance(value, Mapping):
                raise ValueError(f"{source}: {dotted!r} must be a mapping, got {value!r}")
            merge_config(base[key], value, source, _prefix=f"{dotted}.")
        else:
            base[key] = value


def apply_overrides(cfg: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``section.key=value`` strings in place (values parsed as YAML) and return ``cfg``."""
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r}: expected KEY=VALUE, e.g. trainer.max_epochs=3")
        dotted, raw = item.split("=", 1)
        try:
            value = _coerce(yaml.safe_load(raw)) if raw.strip() else None
        except yaml.YAMLError as exc:
            raise ValueError(f"override {item!r}: value is not valid YAML: {exc}") from exc
        keys = dotted.strip().split(".")
        node = cfg
        for depth, key in enumerate(keys):
            free = ".".join(keys[:depth]) in FREE_FORM
            if free and depth == len(keys) - 1:
                node[key] = value
                break
            if not isinstance(node, dict) or key not in node:
                where = ".".join(keys[:depth]) or "the top level"
                options = node if isinstance(node, dict) else {}
                raise ValueError(f"override {item!r}: unknown key {key!r} in {where}{_suggest(key, options)}")
            if depth == len(keys) - 1:
                if isinstance(node[key], dict) and dotted not in FREE_FORM:
                    raise ValueError(
                        f"override {item!r}: {dotted!r} is a section; set one of {sorted(node[key])}"
                    )
                node[key] = value
            else:
                node = node[key]
    return cfg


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


def _suggest(key: str, options: Mapping[str, Any]) -> str:
    close = difflib.get_close_matches(str(key), [str(k) for k in options], n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"{hint} (valid: {', '.join(sorted(map(str, options)))})"


def validate_config(cfg: Mapping[str, Any]) -> None:
    """Cheap checks that catch bad settings before any data is read or a model is built."""
    data, model, trainer = cfg["data"], cfg["model"], cfg["trainer"]
    if data["kind"] not in DATASET_KINDS:
        raise ValueError(f"data.kind={data['kind']!r}: expected one of {DATASET_KINDS}")
    objects = data["objects"]
    if isinstance(objects, int) and not isinstance(objects, bool):
        objects = data["objects"] = [objects]
    if not isinstance(objects, list) or not objects:
        raise ValueError(
            f"data.objects={objects!r}: expected a non-empty list of object ids (one model each)"
        )
    if not all(isinstance(o, int) and not isinstance(o, bool) and o >= 0 for o in objects):
        raise ValueError(f"data.objects={objects!r}: object ids must be non-negative integers")
    if len(set(objects)) != len(objects):
        raise ValueError(f"data.objects={objects!r}: repeated object id")
    if isinstance(data["train_splits"], str):
        data["train_splits"] = [data["train_splits"]]
    if not data["train_splits"]:
        raise ValueError("data.train_splits is empty: name at least one split to train on (e.g. train_pbr)")
    if not 0.0 < float(data["val_fraction"]) < 1.0:
        raise ValueError(f"data.val_fraction={data['val_fraction']!r}: expected a fraction in (0, 1)")
    size = model["input_size"]
    if (
        not isinstance(size, (list, tuple))
        or len(size) != 2
        or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in size)
    ):
        raise ValueError(f"model.input_size={size!r}: expected [height, width], two positive integers")
    pool = model["pool_to"]
    if pool is not None and (not isinstance(pool, (list, tuple)) or len(pool) != 2 or min(pool) <= 0):
        raise ValueError(f"model.pool_to={pool!r}: expected null or [h, w] with positive integers")
    if model["head_dtype"] not in ("float32", "float64"):
        raise ValueError(f"model.head_dtype={model['head_dtype']!r}: expected 'float32' or 'float64'")
    if not isinstance(model["backbone"], str) or not model["backbone"]:
        raise ValueError(f"model.backbone={model['backbone']!r}: expected a backbone name")
    stages = model["trainable_stages"]
    if stages is not None and (not isinstance(stages, int) or isinstance(stages, bool) or stages < 0):
        raise ValueError(f"model.trainable_stages={stages!r}: expected null or a non-negative integer")
    if stages is not None and model["freeze_backbone"]:
        raise ValueError(
            "model.trainable_stages and model.freeze_backbone=true contradict each other; set one"
        )
    if data["cache_features"] and not model["freeze_backbone"] and stages is None:
        raise ValueError(
            "data.cache_features=true needs model.freeze_backbone=true or model.trainable_stages: cached "
            "features of a backbone that trains would go stale"
        )
    for key in ("max_epochs", "batch_size", "devices", "num_nodes"):
        value = trainer[key]
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            if not (key == "devices" and value in ("auto", -1)):
                raise ValueError(f"trainer.{key}={value!r}: expected a positive integer")


ENGINE_MODEL_KEYS = ("trainable_stages",)


def network_config(model_cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The ``model`` section without the engine's own keys: what ``cov2pose.models.build_model`` takes."""
    return {k: copy.deepcopy(v) for k, v in model_cfg.items() if k not in ENGINE_MODEL_KEYS}


def check_backbone_name(name: str) -> None:
    """Raise ValueError naming ``name`` when neither cov2pose nor timm knows such a backbone."""
    import timm

    if name == "efficientnet_lite0" or timm.is_model(name):
        return
    close = difflib.get_close_matches(name, timm.list_models(), n=3)
    hint = f"; close matches: {', '.join(close)}" if close else ""
    raise ValueError(f"model.backbone={name!r}: unknown backbone (not a timm model name){hint}")


def dump_config(cfg: Mapping[str, Any]) -> str:
    """The config as YAML text, in section order."""
    return yaml.safe_dump(_plain(cfg), sort_keys=False)


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value
