"""Rebuild a valid bag from one whose recorder was killed (no metadata.yaml, truncated .mcap).

Keeps every message in the chunks that reached the disk (all but the chunk being written
when the recorder died) and writes a complete .mcap and metadata.yaml. In place by
default, keeping the damaged file as <name>.mcap.damaged; or into -o OUT.
"""

from __future__ import annotations

import argparse

from workcell.bags.recover import recover


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="the damaged bag directory (or its .mcap file)")
    parser.add_argument("-o", "--output", default=None, help="write the recovered bag here instead of in place")
    parser.add_argument("--force", action="store_true", help="rewrite even a bag that looks complete")


def run(args: argparse.Namespace) -> int:
    report = recover(args.bag, out=args.output, force=args.force)
    print(report.summary())
    return 0
