"""Generate the ``tools`` dataset (reaching tasks A-E, tool images, feasibility labels); resumable.

Examples:
  workcell dataset generate tools --out data/tools --split all --workers 2
  workcell dataset generate tools --out data/tools_test --split test --scenes 1250 --seed 0

With ``--split all`` the splits get 16,000 / 800 / 1,250 instances (thesis Table 3.2: 4,000 training
instances per type A-D; 250 test tasks per type A-E), or ``--scenes`` training instances and the others
in proportion. The simulator is not needed: the trial is an exact 2D sweep (tool_synthesis.feasibility).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import fields, replace
from pathlib import Path

from tool_synthesis.dataset import KIND, ToolsDataConfig, generate_split
from workcell.errors import ConfigError

DEFAULT_COUNTS = {"train": 16000, "val": 800, "test": 1250}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument(
        "kind", choices=[KIND], help="tools: reaching tasks A-E with tool images and feasibility labels"
    )
    parser.add_argument("--out", type=Path, required=True, help="dataset directory (created; resumed if it exists)")
    parser.add_argument("--split", default="all", choices=["train", "val", "test", "all"], help="default: all")
    parser.add_argument("--scenes", type=int, default=None, help="instances in the split (with --split all: training)")
    parser.add_argument("--seed", type=int, default=0, help="first seed within the split's range")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a generator option (JSON value), e.g. --set task_res=128",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _config(items: list[str]) -> ToolsDataConfig:
    cfg = ToolsDataConfig()
    names = {f.name for f in fields(cfg)}
    changes = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in names:
            raise ConfigError(f"--set {item!r}: expected FIELD=VALUE with FIELD one of {', '.join(sorted(names))}")
        try:
            v = json.loads(value)
        except json.JSONDecodeError:
            v = value
        changes[key] = tuple(v) if isinstance(v, list) else v
    return replace(cfg, **changes)


def run(args: argparse.Namespace) -> int:
    cfg = _config(args.set)
    if args.split == "all":
        n = args.scenes or DEFAULT_COUNTS["train"]
        plan = [
            ("train", n),
            ("val", max(8, n * DEFAULT_COUNTS["val"] // DEFAULT_COUNTS["train"])),
            ("test", max(10, n * DEFAULT_COUNTS["test"] // DEFAULT_COUNTS["train"])),
        ]
    else:
        plan = [(args.split, args.scenes or DEFAULT_COUNTS[args.split])]
    for split, n in plan:
        entry = generate_split(args.out, split, n, args.seed, args.workers, cfg, progress=not args.no_progress)
        run_ = entry["runs"][-1] if entry.get("runs") else None
        took = f", generated {run_['generated']} in {run_['wall_s']:.1f} s" if run_ else ""
        print(f"{args.out}/{split}: {entry['count']} instances, complete={entry['complete']}{took}")
    return 0
