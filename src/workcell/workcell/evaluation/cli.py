"""Score perception output against ground truth; writes metrics.json, report.md and PNG figures.

TARGET is a dataset directory (has meta.json): the pipeline named by --pred is run on a split
(tabletop: one view per scene, view 0 by default; videos: frames in order, reset() between videos).
Or TARGET is a recorded bag (rosbag2 directory): the perception topics in it (--pred topics, e.g.
/perception) are scored against the simulator's ground-truth topics recorded beside them.

Examples:
  workcell evaluate data/tabletop --pred geometric --split test -o reports/geometric_tabletop
  workcell evaluate data/pushing --pred apex --split test --limit 50 -o reports/apex_pushing
  workcell evaluate bags/run1 --pred /perception -o reports/run1
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
from pathlib import Path
from typing import Any

from workcell.errors import ConfigError, DatasetError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("target", type=Path, help="dataset directory (meta.json) or bag directory")
    parser.add_argument(
        "--pred",
        required=True,
        help="pipeline name (geometric, dreamup3d, obpose, apex) for a dataset; "
        "for a bag, the perception namespace whose topics to score (e.g. /perception)",
    )
    parser.add_argument("--split", default="test", help="dataset split to score (default: test)")
    parser.add_argument("--limit", type=int, default=None, help="score only the first N scenes/videos")
    parser.add_argument("--view", type=int, default=0, help="the view a tabletop pipeline sees (default 0)")
    parser.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="pipeline option (JSON value), passed to make_pipeline; repeatable",
    )
    parser.add_argument("--figures", type=int, default=4, help="scenes drawn in the figures (default 4)")
    parser.add_argument(
        "--allow-incomplete",
        action="store_true",
        help="score a split that has no DONE marker yet (still being generated)",
    )
    parser.add_argument("-o", "--out", type=Path, required=True, help="report directory (created)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_options(items: list[str]) -> dict[str, Any]:
    """``--option KEY=VALUE`` items as a dict; each VALUE is read as JSON, else kept as a string."""
    out: dict[str, Any] = {}
    for item in items:
        k, sep, v = item.partition("=")
        if not sep:
            raise ConfigError(f"--option expects KEY=VALUE, got {item!r}")
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def is_bag(path: Path) -> bool:
    return path.is_dir() and ((path / "metadata.yaml").is_file() or any(path.glob("*.mcap")))


def run(args: argparse.Namespace) -> int:
    from workcell.evaluation.report import now_utc, write_report

    info = {
        "target": str(args.target),
        "pipeline": args.pred,
        "split": args.split,
        "command": "workcell evaluate " + " ".join(shlex.quote(a) for a in sys.argv[2:])
        if len(sys.argv) > 2
        else f"workcell evaluate {args.target} --pred {args.pred}",
        "date_utc": now_utc(),
        "host": platform.node(),
    }
    if (args.target / "meta.json").is_file():
        from workcell.datasets.loader import load_split
        from workcell.evaluation.dataset_eval import EVALUATORS, EvalOptions
        from workcell.pipelines import THESIS_BOX_OPTIONS, make_pipeline

        ds = load_split(args.target, args.split, require_done=not args.allow_incomplete, limit=args.limit)
        if ds.kind not in EVALUATORS:
            raise DatasetError(f"no evaluator for dataset kind {ds.kind!r}")
        options = parse_options(args.option)
        pipeline = make_pipeline(args.pred, **options)
        opts = EvalOptions(view=args.view, figures=args.figures, progress=not args.no_progress)
        if ds.kind in ("tabletop", "clutter") and args.pred in THESIS_BOX_OPTIONS:
            # the thesis's box from the same model and frames, scored beside the pipeline's own boxes
            variant = {k: v for k, v in options.items() if k != "reconstruct"} | THESIS_BOX_OPTIONS[args.pred]
            opts.box_variants["thesis_box"] = make_pipeline(args.pred, **variant)
        result = EVALUATORS[ds.kind](ds, pipeline, opts)
        info.update(
            n_items=len(ds),
            dataset_kind=ds.kind,
            object_set=ds.meta.get("object_set"),
            seeds=[ds.seeds[0], ds.seeds[-1]] if ds.seeds else [],
        )
    elif is_bag(args.target):
        from workcell.evaluation.bag_eval import evaluate_bag

        result, n = evaluate_bag(args.target, args.pred, progress=not args.no_progress, figures=args.figures)
        info.update(n_items=n, split="bag")
    else:
        raise DatasetError(f"{args.target} is neither a dataset (no meta.json) nor a bag (no metadata.yaml / .mcap)")
    paths = write_report(result, args.out, info)
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    return 0
