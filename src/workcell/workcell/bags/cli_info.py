"""Show a bag's topics, types, message counts, duration, rates and gaps.

A gap is an interval longer than --gap-factor times the topic's median period; the
'missing~' column estimates the messages lost in such gaps. Works on recovered bags.
"""

from __future__ import annotations

import argparse
import json

from workcell.bags.info import DEFAULT_GAP_FACTOR, bag_stats, format_stats


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="rosbag2 directory (MCAP storage) or a single .mcap file")
    parser.add_argument("--gap-factor", type=float, default=DEFAULT_GAP_FACTOR, help="gap threshold, x median period")
    parser.add_argument("--json", action="store_true", help="print the statistics as JSON")


def run(args: argparse.Namespace) -> int:
    stats = bag_stats(args.bag, gap_factor=args.gap_factor, progress=not args.json)
    print(json.dumps(stats.as_dict(), indent=2) if args.json else format_stats(stats))
    return 0
