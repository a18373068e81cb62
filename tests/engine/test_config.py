from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import ValidationError

from cov2pose.engine.config import (
    CONFIG_DIR,
    VARIANT_CONFIGS,
    Config,
    apply_overrides,
    config_names,
    dump_config,
    load_config,
)
from cov2pose.models import ModelConfig

FIXTURES = Path(__file__).parent / "fixtures"


def test_every_dataset_has_a_shipped_config():
    assert {"lm", "lmo", "ycbv", "cambridge", "speedplus", "demo"} <= set(config_names())


@pytest.mark.parametrize("name", ["lm", "lmo", "ycbv"])
def test_paper_configs_carry_the_papers_settings(name):
    # section 5.3 and supplementary A of the paper
    cfg = load_config(f"configs/{name}.yaml")
    model, optim, trainer = cfg.model, cfg.optim, cfg.trainer
    assert model.backbone == "tf_efficientnet_b6" and model.input_size == (528, 528) and model.pretrained
    assert model.head == "spd" and model.reeig_eps == 1e-4 and model.spd_dims is None
    assert optim.lr == 1e-4 and optim.stiefel_lr == 1e-2
    assert optim.plateau_factor == 0.5 and optim.plateau_patience == 4
    assert cfg.loss.weight == 1e-3
    assert trainer.batch_size == 8
    assert trainer.max_epochs == (20 if name == "ycbv" else 30)
    assert cfg.data.val_fraction == 0.1
    assert (
        cfg.data.train_splits
        == {"lm": ("train",), "lmo": ("train_pbr",), "ycbv": ("train_real", "train_pbr")}[name]
    )


def test_the_defaults_are_the_papers_settings():
    cfg = Config()
    assert cfg.model.network() == ModelConfig()  # one set of network defaults, the engine's included
    assert (cfg.loss.weight, cfg.optim.lr, cfg.optim.stiefel_lr, cfg.trainer.batch_size) == (
        1e-3,
        1e-4,
        1e-2,
        8,
    )


def test_shipped_configs_all_load():
    for name in config_names():
        load_config(name)


def test_overrides_are_parsed_as_yaml():
    cfg = load_config(
        "lm",
        [
            "data.root=/data/lm",
            "model.head=mlp",
            "trainer.max_epochs=3",
            "model.pool_to=[8, 8]",
            "model.weights=null",
            "optim.lr=5e-4",
            "data.objects=[2]",
            "loss.weight=1e-2",
        ],
    )
    assert cfg.data.root == "/data/lm" and cfg.model.head == "mlp"
    assert cfg.trainer.max_epochs == 3 and cfg.model.pool_to == (8, 8)
    assert cfg.model.weights is None and cfg.optim.lr == 5e-4 and cfg.data.objects == (2,)
    assert cfg.loss.weight == 1e-2


def test_a_config_cannot_change_after_it_is_built():
    cfg = load_config("lm")
    with pytest.raises(ValidationError, match="frozen"):
        cfg.trainer.max_epochs = 3
    assert apply_overrides(cfg, ["trainer.max_epochs=3"]).trainer.max_epochs == 3
    assert cfg.trainer.max_epochs == 30


def test_unknown_key_is_named_with_a_suggestion():
    with pytest.raises(ValueError, match=r"unknown key 'max_epoch'.*did you mean 'max_epochs'"):
        load_config("lm", ["trainer.max_epoch=3"])
    with pytest.raises(ValueError, match="expected KEY=VALUE"):
        load_config("lm", ["trainer.max_epochs"])
    with pytest.raises(ValueError, match="is a section"):
        apply_overrides(load_config("lm"), ["trainer=3"])


def test_unknown_key_in_a_yaml_file_is_named(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("model:\n  backbon: resnet18\n")
    with pytest.raises(ValueError, match=r"bad.yaml: unknown key 'model.backbon'.*did you mean 'backbone'"):
        load_config(path)


@pytest.mark.parametrize(
    "override, message",
    [
        ("data.objects=[]", r"data.objects=\[\]: expected a non-empty list of object ids"),
        ("model.input_size=[528]", r"model.input_size=\[528\]: expected \[height, width\]"),
        ("data.val_fraction=1.5", "data.val_fraction=1.5: expected"),
        ("trainer.batch_size=0", "trainer.batch_size=0: expected an integer >= 1"),
        ("data.kind=kitti", "data.kind='kitti': expected one of 'bop', 'cambridge', 'speedplus'"),
        ("data.cache_features=true", "freeze_backbone"),
        ("loss.weight=-1", "loss.weight=-1: expected"),
        ("optim.plateau_factor=2", "optim.plateau_factor=2: expected"),
        ("model.head=spdnet", "model.head='spdnet': expected one of"),
        ("model.freeze_backbone=maybe", "model.freeze_backbone='maybe': expected true or false"),
        ("synth.scene.elevaton=[0, 90]", "unknown key 'elevaton' in synth.scene; did you mean 'elevation'"),
    ],
)
def test_bad_values_are_refused_naming_the_key(override, message):
    with pytest.raises(ValueError, match=message):
        load_config("lm", [override])


def test_missing_config_file_lists_the_shipped_ones():
    with pytest.raises(FileNotFoundError, match="lm"):
        load_config("no_such_config")


def test_unknown_backbone_is_refused_by_name():
    load_config("lm", ["model.backbone=efficientnet_lite0"])
    with pytest.raises(ValueError, match="model.backbone='efficientnet_b66': unknown backbone"):
        load_config("lm", ["model.backbone=efficientnet_b66"])


def test_scene_settings_are_set_key_by_key():
    cfg = load_config("demo", ["synth.scene.elevation=[0, 90]", "synth.scene.occluder_size=[0.3, 0.5]"])
    assert cfg.synth.scene.elevation == (0.0, 90.0)
    assert cfg.synth.scene.occluder_size == (0.3, 0.5)
    assert cfg.synth.scene.azimuth == (-45.0, 45.0)  # demo.yaml's, kept


def test_network_drops_engine_keys_only():
    cfg = load_config("demo")
    network = cfg.model.network()
    stages = cfg.model.trainable_stages
    assert type(network) is ModelConfig and isinstance(stages, int)
    assert "trainable_stages" not in network.to_dict()
    assert {**network.to_dict(), "trainable_stages": stages} == cfg.model.to_dict()


@pytest.mark.parametrize("name", sorted(VARIANT_CONFIGS))
def test_variant_configs_are_lmo_with_the_ablation_studys_overrides_only(name):
    # one source: the shipped lmo_* configs and `cov2pose ablate`'s paper study cannot drift apart
    from cov2pose.engine.studies.ablation import STUDIES

    overrides = STUDIES["paper"].variants[VARIANT_CONFIGS[name]]
    assert overrides and not (CONFIG_DIR / f"{name}.yaml").exists()
    base, variant = load_config("lmo").to_dict(), load_config(f"configs/{name}.yaml").to_dict()
    assert (variant.pop("name"), variant["trainer"].pop("out_dir")) == (name, f"runs/{name}")
    base.pop("name"), base["trainer"].pop("out_dir")
    changed = {
        f"{section}.{key}"
        for section, values in variant.items()
        if isinstance(values, dict)
        for key in values
        if values[key] != base[section][key]
    }
    set_keys = {item.split("=")[0] for item in overrides}
    assert changed and changed <= set_keys  # the head (or ReEig) and nothing else
    again = apply_overrides(load_config("lmo"), [f"name={name}", f"trainer.out_dir=runs/{name}", *overrides])
    assert load_config(name) == again


def test_every_paper_variant_but_the_full_model_is_a_shipped_config():
    from cov2pose.engine.studies.ablation import STUDIES

    assert set(VARIANT_CONFIGS.values()) == set(STUDIES["paper"].variants) - {"full"}
    assert set(VARIANT_CONFIGS) <= set(config_names())
    assert not list(CONFIG_DIR.glob("lmo_*.yaml"))


def test_extends_starts_from_a_file_beside_or_a_shipped_config(tmp_path):
    (tmp_path / "base.yaml").write_text("extends: lm\ntrainer:\n  max_epochs: 5\n  batch_size: 4\n")
    (tmp_path / "child.yaml").write_text("extends: base\ntrainer:\n  max_epochs: 7\n")
    cfg = load_config(tmp_path / "child.yaml")
    assert (cfg.trainer.max_epochs, cfg.trainer.batch_size, cfg.data.objects) == (
        7,
        4,
        load_config("lm").data.objects,
    )
    (tmp_path / "loop.yaml").write_text("extends: loop\n")
    with pytest.raises(ValueError, match="in a circle"):
        load_config(tmp_path / "loop.yaml")
    (tmp_path / "typo.yaml").write_text("extends: base\ntrainer:\n  max_epoch: 7\n")
    with pytest.raises(ValueError, match=r"typo.yaml: unknown key 'trainer.max_epoch'"):
        load_config(tmp_path / "typo.yaml")


def test_dumped_config_loads_to_the_same_config(tmp_path):
    cfg = load_config("demo", ["data.root=/data/x", "model.pool_to=[2, 2]"])
    path = tmp_path / "again.yaml"
    path.write_text(dump_config(cfg))
    assert load_config(path) == cfg
    assert Config.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_a_checkpoint_config_of_cov2pose_0_1_0_still_loads():
    # JSON as cov2pose 0.1.0 stored it in a checkpoint's metadata (plain dicts, the demo config)
    old = json.loads((FIXTURES / "checkpoint_config_v0.1.0.json").read_text())
    cfg = Config.from_dict(old["config"])
    then = [  # 0.1.0's demo recipe and budget
        "synth.n_train=6000",
        "trainer.max_epochs=13",
        "optim.schedule=plateau",
        "optim.stiefel_lr=1e-2",  # the paper's, which 0.1.0's demo kept
        "model.trainable_stages=1",
        "synth.write_depth=true",  # no key in 0.1.0 (its demo code wrote no depth): the default
        "demo.quick=[synth.n_train=800, synth.n_test=100, trainer.max_epochs=12]",
    ]
    expected = load_config("demo", ["data.root=/data/demo/data", "trainer.out_dir=/data/demo/run", *then])
    assert cfg == expected
    assert ModelConfig.from_dict(old["model_config"]) == expected.model.network()
    # written back, it holds every old key with its old value; keys added since hold their defaults
    assert _nested_subset(old["config"], cfg.to_dict())


def _nested_subset(small: dict, large: dict) -> bool:
    return all(
        key in large
        and (_nested_subset(value, large[key]) if isinstance(value, dict) else large[key] == value)
        for key, value in small.items()
    )


@pytest.mark.parametrize("key", ["limit_train_batches", "limit_val_batches"])
@pytest.mark.parametrize("value", ["0", "0.0", "-1", "1.5"])
def test_defect19_10_no_batches_to_train_or_validate_is_refused(key, value):
    # 0 batches (or a share of 0 or over 1) trained or validated nothing and ended with "best checkpoint None"
    expected = rf"^config: trainer\.{key}={value}: expected null or an integer >= 1"
    with pytest.raises(ValueError, match=expected):
        load_config("demo", [f"trainer.{key}={value}"])
    for fine in ("1", "0.5", "1.0", "null"):
        load_config("demo", [f"trainer.{key}={fine}"])


BILLION_LAUGHS = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 9)}]\n" for i in range(8)
)


def test_defect19_19_yaml_aliases_that_expand_beyond_a_bound_are_refused(tmp_path):
    path = tmp_path / "laughs.yaml"
    path.write_text(BILLION_LAUGHS)  # ~400 bytes, 9**9 values written out
    assert len(BILLION_LAUGHS) < 500
    with pytest.raises(ValueError, match=r"laughs.yaml: its aliases expand to over 10000 values") as info:
        load_config(path)
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=r"override 'name=.*aliases expand to over 10000"):
        load_config("lm", ["name=" + BILLION_LAUGHS.replace("\n", ", ").join("{}")])
    (tmp_path / "loop.yaml").write_text("a: &a [1, *a]\n")
    with pytest.raises(ValueError, match="loop.yaml: an alias refers to a value that holds it"):
        load_config(tmp_path / "loop.yaml")
    # a few aliases, as a config might use them, still load
    (tmp_path / "ok.yaml").write_text("data:\n  test_split: &split train\n  train_splits: [*split]\n")
    assert load_config(tmp_path / "ok.yaml").data.train_splits == ("train",)


def test_a_config_file_that_is_not_utf8_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("name: caf\xe9\n".encode("latin-1"))
    with pytest.raises(ValueError, match=r"^config .*latin1.yaml: not UTF-8 text \(byte 9\)"):
        load_config(path)
