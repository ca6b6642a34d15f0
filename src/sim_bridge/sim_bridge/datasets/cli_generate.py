"""Generate a simulated dataset (resumable: existing files are kept, files are written atomically).

Examples:
  workcell dataset generate tabletop --out data/tabletop --split all --workers 2
  workcell dataset generate tabletop --out data/tabletop_heldout --heldout --scenes 200
  workcell dataset generate pushing --out data/pushing --split train --scenes 2000 --seed 0
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sim_bridge.datasets.generate import GenerateRequest, generate
from sim_bridge.datasets.kinds import KINDS

DEFAULT_COUNTS = {"train": 2000, "val": 200, "test": 200}  # the thesis's P2D split sizes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument(
        "kind", choices=sorted(KINDS), help="; ".join(f"{k}: {v.description}" for k, v in KINDS.items())
    )
    parser.add_argument("--out", type=Path, required=True, help="dataset directory (created; resumed if it exists)")
    parser.add_argument(
        "--split",
        default="all",
        choices=["train", "val", "test", "all"],
        help="which split; 'all' = train, val and test with the default sizes (default: all)",
    )
    parser.add_argument(
        "--scenes",
        type=int,
        default=None,
        help="scenes (videos) in the split; with --split all, the training count "
        "(val and test get a tenth each); default 2000/200/200",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="first seed within the split's range (scene seeds = split base + seed + i)"
    )
    parser.add_argument("--workers", type=int, default=2, help="processes, each with its own simulator (default 2)")
    parser.add_argument("--resolution", type=int, default=None, help="square image size (default 128)")
    parser.add_argument(
        "--heldout",
        action="store_true",
        help="use the sim's held-out objects and held-out seeds; writes a test split only",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a generator config field (JSON value), e.g. --set n_views=2",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _plan(args: argparse.Namespace) -> list[tuple[str, int]]:
    if args.heldout:
        return [("test", args.scenes or DEFAULT_COUNTS["test"])]
    if args.split == "all":
        n = args.scenes or DEFAULT_COUNTS["train"]
        return [("train", n), ("val", max(1, n // 10)), ("test", max(1, n // 10))]
    return [(args.split, args.scenes or DEFAULT_COUNTS[args.split])]


def _overrides(args: argparse.Namespace) -> dict:
    from workcell.errors import ConfigError

    out = {}
    if args.resolution is not None:
        out["resolution"] = args.resolution
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--set expects FIELD=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
        if isinstance(out[key], list):
            out[key] = tuple(out[key])
    return out


def run(args: argparse.Namespace) -> int:
    overrides = _overrides(args)
    for split, n in _plan(args):
        entry = generate(
            GenerateRequest(
                kind=args.kind,
                out=args.out,
                split=split,
                n_scenes=n,
                seed_offset=args.seed,
                workers=args.workers,
                heldout=args.heldout,
                overrides=overrides,
                progress=not args.no_progress,
            )
        )
        run_ = entry["runs"][-1] if entry.get("runs") else None
        took = f", generated {run_['generated']} in {run_['wall_s']:.1f} s" if run_ else ""
        print(f"{args.out}/{split}: {entry['count']} files, complete={entry['complete']}{took}")
    return 0
