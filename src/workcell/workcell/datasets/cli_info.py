"""Summarise a generated dataset: kind, object set, splits, counts, completeness, size, generation times."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from workcell.datasets.format import DONE_MARKER, PREFIX, read_meta


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset directory (holds meta.json)")
    parser.add_argument("--json", action="store_true", help="print meta.json plus file counts as JSON")


def run(args: argparse.Namespace) -> int:
    meta = read_meta(args.dataset)
    counts = {}
    for split in sorted(meta["splits"]):
        d = args.dataset / split
        counts[split] = {
            "files": len(list(d.glob(f"{PREFIX[meta['kind']]}_*.npz"))) if d.is_dir() else 0,
            "done": (d / DONE_MARKER).is_file(),
        }
    if args.json:
        print(json.dumps({**meta, "on_disk": counts}, indent=2))
        return 0
    print(f"{args.dataset}: kind={meta['kind']} object_set={meta['object_set']} format={meta['format_version']}")
    print(f"  catalogue ({len(meta['catalogue'])}): {', '.join(meta['catalogue'])}")
    gen = ", ".join(f"{k}={v}" for k, v in meta["generator"].items())
    print(f"  generator: {gen}")
    for split, entry in sorted(meta["splits"].items()):
        c = counts[split]
        runs = entry.get("runs", [])
        secs = sum(r["wall_s"] for r in runs)
        made = sum(r["generated"] for r in runs)
        rate = f", {made} generated in {secs:.0f} s ({secs / made:.3f} s each, wall)" if made else ""
        print(
            f"  {split}: {c['files']}/{entry['count']} files from seed {entry['first_seed']}, "
            f"done={c['done']}, {entry['bytes'] / 1e6:.1f} MB{rate}"
        )
    return 0
