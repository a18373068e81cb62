"""``cov2pose score RESULTS_CSV --data DIR --out DIR``: ADD(-S), the errors and the BOP AR of any method's
BOP19 results CSV on a BOP split, as the BOP toolkit scores a submission
(:func:`cov2pose.engine.inference.scoring.score_results`)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", metavar="RESULTS_CSV", help="a BOP19 results CSV of DATA's SPLIT")
    parser.add_argument(
        "--data", required=True, help="the BOP dataset root (models/, models_info.json, SPLIT/)"
    )
    parser.add_argument("--split", default="test", help="the split the results are of (default: test)")
    parser.add_argument("--out", required=True, help="output directory (metrics.json, report.md)")
    parser.add_argument(
        "--objects", default=None, help="comma-separated object ids (default: every object with a target)"
    )
    parser.add_argument(
        "--dataset",
        default=None,
        help="dataset name that picks the BOP toolkit's ADD-S objects (lm, lmo, ycbv; default: the folder's "
        "name; others read the symmetries of models_info.json)",
    )
    parser.add_argument("--metrics", default="add,ar", help="add (ADD(-S), AUC) and/or ar (VSD, MSSD, MSPD)")


def run(args: argparse.Namespace) -> int:
    import json

    from cov2pose._files import check_output_dir, write_text_atomic, writing_into
    from cov2pose.engine.inference.bop_ar import AR_KEYS
    from cov2pose.engine.inference.evaluation import ADD_S_KEY, render_report, summarize
    from cov2pose.engine.inference.scoring import score_results

    objects = _object_ids(args.objects)
    check_output_dir(args.out, "score")  # before the scoring's work
    metrics = score_results(args.results, args.data, args.split, objects, args.metrics, args.dataset)
    with writing_into(args.out, "score", ("metrics.json", "report.md")) as staging:
        write_text_atomic(staging / "metrics.json", json.dumps(metrics, indent=2) + "\n")
        write_text_atomic(staging / "report.md", render_report(metrics))
    print(summarize(metrics, (ADD_S_KEY, *AR_KEYS)))
    if metrics["estimates_not_scored"]:
        print(
            f"{metrics['estimates_not_scored']} estimates of images or objects without a target: not scored"
        )
    print(f"wrote {args.out}/metrics.json and report.md")
    return 0


def _object_ids(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        ids = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(f"--objects {text!r}: expected comma-separated object ids, e.g. 1,5") from None
    if not ids or min(ids) < 1:
        raise ValueError(f"--objects {text!r}: expected comma-separated object ids >= 1, e.g. 1,5")
    return ids
