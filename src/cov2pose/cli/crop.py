"""``cov2pose crop SOURCE OUT``: object-centred virtual-camera crops of a BOP dataset (see
:mod:`cov2pose.data.object_crop`), and ``--uncrop`` to map a results CSV of the crops back."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", metavar="SOURCE", help="the BOP dataset root to crop")
    parser.add_argument("out", metavar="OUT", help="the cropped dataset to write (a new or empty folder)")
    parser.add_argument(
        "--objects", nargs="+", type=int, default=None, metavar="ID", help="object ids to crop around"
    )
    parser.add_argument(
        "--splits",
        nargs="+",
        default=["train_pbr", "test"],
        metavar="SPLIT",
        help="splits to crop (default: train_pbr test); the first one chooses the focal length",
    )
    parser.add_argument("--size", type=int, default=256, help="side of each square crop, px (default 256)")
    parser.add_argument(
        "--focal",
        type=float,
        default=None,
        help="the virtual camera's focal length, px (default: the median box spans size / box-scale)",
    )
    parser.add_argument(
        "--box-scale", type=float, default=1.5, help="crop side / median box side (default 1.5)"
    )
    parser.add_argument(
        "--detections",
        metavar="JSON",
        default=None,
        help="a BOP detections file ([{scene_id, image_id, category_id, bbox, score}]): crop the test splits "
        "around its boxes instead of the ground truth's (a target without a detection is a miss)",
    )
    parser.add_argument(
        "--jitter",
        type=float,
        default=0.0,
        help="move the training splits' box centres by up to this fraction of the box (default 0)",
    )
    parser.add_argument("--seed", type=int, default=0, help="the seed of --jitter (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--uncrop",
        metavar="RESULTS_CSV",
        default=None,
        help="instead of cropping: map this results CSV of OUT's test split (the last of --splits) back to "
        "SOURCE's images (written next to it with the suffix _uncropped)",
    )


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from cov2pose.data.object_crop import CROP_INFO, CropSpec, crop_dataset, uncrop_results

    if args.uncrop is not None:
        csv = Path(args.uncrop)
        target = csv.with_name(f"{csv.stem}_uncropped{csv.suffix}")
        if target.exists():
            raise FileExistsError(f"{target}: exists; remove it first (cov2pose crop never overwrites)")
        uncrop_results(csv, args.out, target, split=args.splits[-1])
        print(f"wrote {target}: the poses of {csv} in the images and cameras of {args.source}")
        return 0
    if not args.objects:
        raise ValueError("--objects: expected the ids of the objects to crop around, e.g. --objects 1")
    spec = CropSpec(
        size=args.size, focal=args.focal, box_scale=args.box_scale, jitter=args.jitter, seed=args.seed
    )
    out = crop_dataset(
        args.source, args.out, args.splits, args.objects, spec, not args.no_progress, args.detections
    )
    info = json.loads((out / CROP_INFO).read_text(encoding="utf-8"))
    print(f"wrote a cropped BOP dataset to {out}")
    for split, source in info["box"].items():
        print(f"  {split} boxes: {source}")
    for split, missed in info["targets_without_detection"].items():
        print(
            f"  {split}: {len(missed)} targets have no detection and no image (listed in {out / CROP_INFO}); "
            "cov2pose evaluate on OUT counts them as failures"
        )
    return 0
