"""``cov2pose boxes RESULTS_CSV DATA OUT``: the 2D boxes of a results CSV's poses as a BOP detections file,
so that a whole-image model can be the detector of a model trained on crops (``cov2pose crop --detections``;
see :func:`cov2pose.data.detections.detections_from_poses`)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", metavar="RESULTS_CSV", help="a BOP19 results CSV of DATA's SPLIT")
    parser.add_argument("data", metavar="DATA", help="the BOP dataset root the results are of")
    parser.add_argument("out", metavar="OUT", help="the detections JSON to write (a new file)")
    parser.add_argument("--split", default="test", help="the split the results are of (default: test)")


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from cov2pose.data.detections import detections_from_poses
    from cov2pose.data.results import read_results_csv

    out = Path(args.out)
    if out.exists():
        raise FileExistsError(f"{out}: exists; remove it first (cov2pose boxes never overwrites)")
    rows = read_results_csv(args.results)
    entries = detections_from_poses(args.data, args.split, rows)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(entries, indent=1) + "\n", encoding="utf-8")
    print(
        f"wrote {out}: {len(entries)} boxes of the {len(rows)} poses of {args.results} "
        f"({len(rows) - len(entries)} behind the camera or outside their image)"
    )
    return 0
