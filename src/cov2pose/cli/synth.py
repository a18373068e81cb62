"""``cov2pose synth OUT_DIR``: write a synthetic BOP dataset (see ``generate_dataset``)."""

from __future__ import annotations

import argparse

# Duplicated from objects.DEFAULT_OBJECTS so that building the parser imports nothing heavy.
_DEFAULT_OBJECTS_HELP = "duck mug teddy bunny"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "out_dir", metavar="OUT_DIR", help="folder to write the BOP dataset into (new or empty)"
    )
    parser.add_argument(
        "--mesh",
        dest="meshes",
        action="append",
        default=[],
        metavar="PATH",
        help="mesh file of your own object (OBJ/PLY/GLB; mm, or m if smaller than 5 units); repeatable",
    )
    parser.add_argument(
        "--objects",
        nargs="+",
        default=None,
        metavar="NAME",
        help=f"default objects to use (default: {_DEFAULT_OBJECTS_HELP}, or none when --mesh is given)",
    )
    parser.add_argument(
        "--train", dest="n_train", type=int, default=200, metavar="N", help="training images (default 200)"
    )
    parser.add_argument(
        "--test", dest="n_test", type=int, default=50, metavar="M", help="test images (default 50)"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed; same seed, same files (default 0)")
    parser.add_argument("--width", type=int, default=640, metavar="W", help="image width (default 640)")
    parser.add_argument("--height", type=int, default=480, metavar="H", help="image height (default 480)")
    parser.add_argument(
        "--occluders", type=int, default=2, metavar="K", help="distractors per image (default 2)"
    )
    parser.add_argument("--workers", type=int, default=1, metavar="J", help="parallel processes (default 1)")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a dataset that synth wrote in OUT_DIR (others: refused)",
    )
    parser.add_argument("--jpg", action="store_true", help="write rgb/ as JPEG instead of PNG")
    parser.add_argument(
        "--symmetry",
        dest="symmetries",
        action="append",
        default=[],
        metavar="NAME=WHAT",
        help="state an object's symmetry for models_info.json: detect (default for meshes), none, "
        "continuous:AXIS or discrete:AXIS:ORDER (AXIS x, y or z, through the bounding-box centre); "
        "NAME is a catalogue name or a mesh file's stem; repeatable",
    )


def run(args: argparse.Namespace) -> int:
    from cov2pose.data.synthetic import SynthSpec, generate_dataset

    fields = ("objects", "meshes", "n_train", "n_test", "seed", "width", "height", "occluders")
    spec = SynthSpec(
        **{name: getattr(args, name) for name in fields},
        rgb_format="jpg" if args.jpg else "png",
        symmetries=_parse_symmetries(args.symmetries),
    )
    out = generate_dataset(args.out_dir, spec, workers=args.workers, overwrite=args.overwrite)
    print(f"wrote a BOP dataset to {out}")
    return 0


def _parse_symmetries(items: list[str]) -> dict[str, str]:
    statements = {}
    for item in items:
        name, sep, statement = item.partition("=")
        if not sep or not name or not statement:
            raise ValueError(f"--symmetry {item!r}: expected NAME=WHAT, e.g. cup=continuous:z")
        statements[name] = statement
    return statements
