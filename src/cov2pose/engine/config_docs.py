"""docs/CONFIG.md, the reference of every config key, generated from the schema (engine.config).

    python -m cov2pose.engine.config_docs docs/CONFIG.md    # rewrite it after changing a section
    python -m cov2pose.engine.config_docs --check docs/CONFIG.md
    python -m cov2pose.engine.config_docs --json-schema config.schema.json   # for an editor's YAML checks

Each key's type and bounds come from its annotation (worded as the error messages word them), its default
from the field and its text from the attribute docstring; a test checks the committed file is up to date.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cov2pose._typed_config import Section, describe, section_of
from cov2pose.engine.config import Config

HEADER = """# Config reference

Generated from the schema by `python -m cov2pose.engine.config_docs docs/CONFIG.md`; do not edit by hand.
A config file (YAML, see `src/cov2pose/configs/`) sets any of these keys, `extends: NAME` starts it from
another config, and `cov2pose train CONFIG key.sub=value ...` overrides them on the command line (values
read as YAML). An unknown key, or a value outside what a key takes, is refused with one line naming it.
`python -m cov2pose.engine.config_docs --json-schema FILE` writes the same schema as JSON Schema.
"""


def config_reference() -> str:
    """The Markdown text of docs/CONFIG.md."""
    parts = [HEADER, _table(Config, "")]
    for name, field in Config.model_fields.items():
        parts += _sections(section_of(field.annotation), name)
    return "\n".join(parts)


def _sections(cls: type[Section] | None, dotted: str) -> list[str]:
    if cls is None:
        return []
    parts = [f"## `{dotted}`\n\n{_one_paragraph(cls.__doc__ or '')}\n", _table(cls, dotted)]
    for name, field in cls.model_fields.items():
        parts += _sections(section_of(field.annotation), f"{dotted}.{name}")
    return parts


def _table(cls: type[Section], dotted: str) -> str:
    rows = ["| key | default | takes | what it is |", "|---|---|---|---|"]
    for name, field in cls.model_fields.items():
        if section_of(field.annotation) is not None:
            continue
        key = f"{dotted}.{name}" if dotted else name
        default = json.dumps(field.default.to_dict() if isinstance(field.default, Section) else field.default)
        takes = describe(field.annotation, field.metadata)
        rows.append(
            f"| `{key}` | `{default}` | {_cell(takes)} | {_cell(_one_paragraph(field.description or ''))} |"
        )
    return "\n".join(rows) + "\n"


def _one_paragraph(text: str) -> str:
    return " ".join(text.split())


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write (or --check) the config reference")
    parser.add_argument("path", type=Path, help="docs/CONFIG.md")
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is not up to date")
    parser.add_argument("--json-schema", action="store_true", help="write the JSON Schema instead")
    args = parser.parse_args(argv)
    text = json.dumps(Config.model_json_schema(), indent=2) + "\n" if args.json_schema else config_reference()
    if args.check:
        current = args.path.read_text(encoding="utf-8") if args.path.is_file() else ""
        if current != text:
            print(f"{args.path} is out of date: run python -m cov2pose.engine.config_docs {args.path}")
            return 1
        return 0
    from cov2pose._files import write_text_atomic

    write_text_atomic(args.path, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
