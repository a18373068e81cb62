"""The ``cov2pose`` command.

Each subcommand lives in the subpackage that implements it and exposes two functions:
``add_arguments(parser)`` and ``run(args) -> int``. They are imported lazily so that
``cov2pose --help`` stays fast and one broken subcommand cannot break the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("cov2pose.data.synthetic.cli", "write a synthetic BOP dataset rendered on the CPU"),
    "train": ("cov2pose.engine.cli_train", "train a Cov2Pose model from a YAML config"),
    "evaluate": ("cov2pose.engine.cli_evaluate", "evaluate a checkpoint on a dataset split"),
    "predict": ("cov2pose.engine.cli_predict", "predict poses for images without ground truth"),
    "demo": ("cov2pose.engine.cli_demo", "synthesise data, train, evaluate: the whole pipeline on the CPU"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cov2pose", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if not exc.name or not module_name.startswith(exc.name):
                raise
            p.set_defaults(_unavailable=f"'cov2pose {name}' is not built yet ({module_name} is missing)")
            continue
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def _version() -> str:
    from cov2pose import __version__

    return f"cov2pose {__version__}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    if getattr(args, "_unavailable", None):
        print(f"cov2pose: {args._unavailable}", file=sys.stderr)
        return 3
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("cov2pose: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
