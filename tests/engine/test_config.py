from __future__ import annotations

import pytest

from cov2pose.engine.config import apply_overrides, config_names, load_config


def test_every_dataset_has_a_shipped_config():
    assert {"lm", "lmo", "ycbv", "cambridge", "speedplus", "demo"} <= set(config_names())


@pytest.mark.parametrize("name", ["lm", "lmo", "ycbv"])
def test_paper_configs_carry_the_papers_settings(name):
    # section 5.3 and supplementary A of the paper
    cfg = load_config(f"configs/{name}.yaml")
    model, optim, trainer = cfg["model"], cfg["optim"], cfg["trainer"]
    assert model["backbone"] == "tf_efficientnet_b6" and model["input_size"] == [528, 528]
    assert model["head"] == "spd" and model["reeig_eps"] == 1e-4 and model["spd_dims"] is None
    assert optim["lr"] == 1e-4 and optim["stiefel_lr"] == 1e-2
    assert optim["plateau_factor"] == 0.5 and optim["plateau_patience"] == 4
    assert cfg["loss"]["weight"] == 1e-3
    assert trainer["batch_size"] == 8
    assert trainer["max_epochs"] == (20 if name == "ycbv" else 30)
    assert cfg["data"]["val_fraction"] == 0.1
    assert (
        cfg["data"]["train_splits"]
        == {"lm": ["train"], "lmo": ["train_pbr"], "ycbv": ["train_real", "train_pbr"]}[name]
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
        ],
    )
    assert cfg["data"]["root"] == "/data/lm" and cfg["model"]["head"] == "mlp"
    assert cfg["trainer"]["max_epochs"] == 3 and cfg["model"]["pool_to"] == [8, 8]
    assert cfg["model"]["weights"] is None and cfg["optim"]["lr"] == 5e-4 and cfg["data"]["objects"] == [2]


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
    with pytest.raises(ValueError, match=r"bad.yaml: unknown key 'model.backbon'"):
        load_config(path)


@pytest.mark.parametrize(
    "override, message",
    [
        ("data.objects=[]", "non-empty list of object ids"),
        ("model.input_size=[528]", "model.input_size"),
        ("data.val_fraction=1.5", "data.val_fraction"),
        ("trainer.batch_size=0", "trainer.batch_size"),
        ("data.kind=kitti", "data.kind"),
        ("data.cache_features=true", "freeze_backbone"),
    ],
)
def test_bad_values_are_refused_naming_the_key(override, message):
    with pytest.raises(ValueError, match=message):
        load_config("lm", [override])


def test_missing_config_file_lists_the_shipped_ones():
    with pytest.raises(FileNotFoundError, match="lm"):
        load_config("no_such_config")


def test_unknown_backbone_is_refused_by_name():
    from cov2pose.engine.config import check_backbone_name

    check_backbone_name("efficientnet_lite0")
    check_backbone_name("tf_efficientnet_b6")
    with pytest.raises(ValueError, match="efficientnet_b66"):
        check_backbone_name("efficientnet_b66")


def test_free_form_scene_settings_accept_new_keys():
    cfg = load_config("demo", ["synth.scene.elevation=[0, 90]", "synth.scene.occluder_size=[0.3, 0.5]"])
    assert cfg["synth"]["scene"]["elevation"] == [0, 90]
    assert cfg["synth"]["scene"]["occluder_size"] == [0.3, 0.5]


def test_network_config_drops_engine_keys_only():
    from cov2pose.engine.config import network_config
    from cov2pose.models import DEFAULT_MODEL_CONFIG

    cfg = load_config("demo")
    assert set(network_config(cfg["model"])) == set(DEFAULT_MODEL_CONFIG)


@pytest.mark.parametrize("variant", ["mlp_head", "channel_spd", "log_tangent", "euler_spd", "gap_mlp"])
def test_ablation_configs_change_only_the_head(variant):
    base, ablation = load_config("lmo"), load_config(f"lmo_{variant}")
    assert ablation["model"].pop("head") != base["model"].pop("head") == "spd"
    assert ablation["trainer"].pop("out_dir") != base["trainer"].pop("out_dir")
    ablation.pop("name"), base.pop("name")
    assert ablation == base
