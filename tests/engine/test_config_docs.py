from __future__ import annotations

from pathlib import Path

from cov2pose.engine.config import Config, load_config
from cov2pose.engine.config_docs import config_reference, main

CONFIG_MD = Path(__file__).resolve().parents[2] / "docs" / "CONFIG.md"


def test_the_committed_config_reference_is_up_to_date():
    assert CONFIG_MD.read_text(encoding="utf-8") == config_reference(), (
        "docs/CONFIG.md is stale: run python -m cov2pose.engine.config_docs docs/CONFIG.md"
    )
    assert main(["--check", str(CONFIG_MD)]) == 0


def test_the_reference_lists_every_key_with_its_default(tmp_path):
    text = config_reference()
    defaults = Config().to_dict()
    for section, values in defaults.items():
        if not isinstance(values, dict):
            assert f"| `{section}` |" in text
            continue
        for key, value in values.items():
            if isinstance(value, dict) and f"## `{section}.{key}`" in text:  # a nested section's table
                assert all(f"| `{section}.{key}.{sub}` |" in text for sub in value)
            else:
                assert f"| `{section}.{key}` |" in text
    for key in ("elevation", "background", "occluders"):
        assert f"| `synth.scene.{key}` |" in text
    assert "| `trainer.batch_size` | `8` | an integer >= 1 |" in text  # the paper's batch size
    stale = tmp_path / "CONFIG.md"
    stale.write_text(text.replace("batch_size", "batch"))
    assert main(["--check", str(stale)]) == 1


def test_the_reference_words_what_a_key_takes_as_its_error_does():
    # one wording for the docs and for the refusal
    text = config_reference()
    for override, takes in [
        ("trainer.batch_size=0", "an integer >= 1"),
        ("data.kind=kitti", "one of 'bop', 'cambridge', 'speedplus'"),
        ("optim.plateau_factor=2", "a finite number in (0.0, 1.0)"),
    ]:
        try:
            load_config("lm", [override])
        except ValueError as exc:
            assert str(exc).endswith(f"expected {takes}") and f"| {takes} |" in text
        else:
            raise AssertionError(f"{override} was accepted")


def test_the_json_schema_states_the_bounds(tmp_path):
    import json

    path = tmp_path / "config.schema.json"
    assert main(["--json-schema", str(path)]) == 0
    trainer = json.loads(path.read_text())["$defs"]["TrainerConfig"]
    assert trainer["additionalProperties"] is False
    assert trainer["properties"]["batch_size"] == {**trainer["properties"]["batch_size"], "minimum": 1}
