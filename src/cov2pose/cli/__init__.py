"""The ``cov2pose`` command.

Each subcommand is a module of this package (``cov2pose.cli.train``, ...), a thin adapter over the
engine's rooms, and exposes two functions:
``add_arguments(parser)`` (light: it imports nothing heavy, so that ``cov2pose --help`` stays fast) and
``run(args) -> int``, which imports what it needs. An error that says what to fix (``ValueError``,
``OSError``, :class:`cov2pose.errors.UserError`) is printed here as one line, with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from typing import Any

from cov2pose.errors import UserError

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("cov2pose.cli.synth", "write a synthetic BOP dataset rendered on the CPU"),
    "train": ("cov2pose.cli.train", "train a Cov2Pose model from a YAML config"),
    "evaluate": ("cov2pose.cli.evaluate", "evaluate a checkpoint on a dataset split"),
    "score": (
        "cov2pose.cli.score",
        "ADD(-S) and the BOP AR of any method's BOP19 results CSV on a BOP split (no model needed)",
    ),
    "predict": ("cov2pose.cli.predict", "predict poses for images without ground truth"),
    "export": (
        "cov2pose.cli.export",
        "write a checkpoint as a torch.export program (.pt2) that runs without cov2pose",
    ),
    "crop": (
        "cov2pose.cli.crop",
        "object-centred crops of a BOP dataset as a virtual camera (ground-truth or detected 2D boxes)",
    ),
    "boxes": (
        "cov2pose.cli.boxes",
        "the 2D boxes of a results CSV's poses as a BOP detections file (a detector for crop --detections)",
    ),
    "two-stage": (
        "cov2pose.cli.two_stage",
        "a whole-image model and a crop model around its estimates per object, on any BOP dataset",
    ),
    "demo": ("cov2pose.cli.demo", "synthesise data, train, evaluate: the whole pipeline on the CPU"),
    "benchmark": (
        "cov2pose.cli.benchmark",
        "the LM-O-like CPU benchmark: four objects, rendered to report",
    ),
    "ablate": ("cov2pose.cli.ablate", "the paper's ablations or the symmetry pilot: variants x seeds"),
    "figure1": (
        "cov2pose.cli.figure1",
        "Figure 1: covariance vs feature distances against pose distance",
    ),
}


class CommandParser(argparse.ArgumentParser):
    """An argument parser that knows its subcommands' parsers (``commands``: name -> parser)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.commands: dict[str, argparse.ArgumentParser] = {}


def build_parser() -> CommandParser:
    """The ``cov2pose`` parser; ``parser.commands`` maps each subcommand to its own parser."""
    parser = CommandParser(prog="cov2pose", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=argparse.ArgumentParser)
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        module = importlib.import_module(module_name)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
        parser.commands[name] = p
    return parser


def parse_args(parser: CommandParser, argv: list[str] | None = None) -> argparse.Namespace:
    """Parse the command line; a subcommand's options may come anywhere among its positional arguments
    (``cov2pose train demo --resume auto k=v`` = ``cov2pose train --resume auto demo k=v``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    at = next((i for i, word in enumerate(argv) if not word.startswith("-")), None)
    if at is None or argv[at] not in parser.commands:
        return parser.parse_args(argv)  # help, version, no command or an unknown one: argparse's own words
    if argv[:at]:
        parser.parse_args(argv[:at])  # --help and --version exit here, anything else is an error
    # argparse's plain parse ends a positional nargs="*" at the first option; the intermixed parse does not
    args = parser.commands[argv[at]].parse_intermixed_args(argv[at + 1 :])
    args.command = argv[at]
    return args


def _version() -> str:
    from cov2pose import __version__

    return f"cov2pose {__version__}"


def main(argv: list[str] | None = None) -> int:
    from cov2pose._malloc import tune_glibc_malloc

    tune_glibc_malloc()  # before torch allocates: ~2x faster CPU convolutions here (see cov2pose._malloc)
    parser = build_parser()
    args = parse_args(parser, argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("cov2pose: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, UserError) as exc:
        print(f"cov2pose {args.command}: {one_line(exc)}", file=sys.stderr)
        return 2


def one_line(exc: BaseException) -> str:
    """The exception's message on one line (YAML and OS errors span several).

    An error raised in a DataLoader worker arrives with the worker's traceback in its message; its last line
    (``module.Error: message``) is the original message.
    """
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if any(line.startswith("Original Traceback") for line in lines):
        match = re.fullmatch(r"[\w.]+: (.*)", lines[-1])
        return match.group(1) if match else lines[-1]
    return " ".join(lines) or type(exc).__name__
