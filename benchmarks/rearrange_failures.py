"""What went wrong in rearrangement episodes: failed steps and non-"done" endings, counted per task.

    .venv/bin/python benchmarks/rearrange_failures.py benchmarks/results/rearrange.json [--perception dreamup3d]
        [--out benchmarks/results/rearrange_failures]

Reads a `workcell bench rearrange` JSON (its per-episode steps and end messages) and writes OUT.md / OUT.json: for
each task, the failed steps grouped by their reason (the text after "failed", object names kept) and the endings
other than "done" grouped by message. Nothing is re-run.
"""

from __future__ import annotations

import argparse
import json
import re
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STEP = re.compile(r"^(?:place|buffer) \d+: failed (.*)$")


def tally(result: dict, perception: str) -> dict[str, dict[str, dict[str, int]]]:
    """{task: {"failed_steps": {reason: n}, "endings": {message: n}, "episodes": {"all": n}}} of one perception's row."""
    rows = [r for r in result["rows"] if r["perception"] == perception]
    if not rows:
        raise SystemExit(f"no {perception!r} row in this file (rows: {', '.join(r['perception'] for r in result['rows'])})")
    out: dict[str, dict[str, dict[str, int]]] = {}
    for task, t in rows[0]["tasks"].items():
        steps, ends = Counter(), Counter()
        for ep in t["per_episode"]:
            if ep["status"] != "done":
                ends[f"{ep['status']}: {ep['message']}"] += 1
            for s in ep["steps"]:
                m = STEP.match(s)
                if m:
                    steps[m.group(1)] += 1
        out[task] = {"failed_steps": dict(steps.most_common()), "endings": dict(ends.most_common()),
                     "episodes": {"all": len(t["per_episode"])}}
    return out



def main(argv: list[str] | None = None) -> int:
    from workcell.paths import repo_relative

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", type=Path, help="a `workcell bench rearrange` JSON")
    p.add_argument("--perception", default="dreamup3d", help="which row (default dreamup3d)")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "rearrange_failures", help="OUT.md / OUT.json")
    args = p.parse_args(argv)
    res = tally(json.loads(args.result.read_text()), args.perception)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"source": str(args.result), "perception": args.perception,
                                                          "tasks": res}, indent=2) + "\n")
    md = [f"# Rearrangement failures ({args.perception})", "",
          f"Command: `python benchmarks/rearrange_failures.py {repo_relative(args.result)} --perception {args.perception} "
          f"--out {repo_relative(args.out)}`.", ""]
    for task, t in res.items():
        md += [f"## {task} ({t['episodes']['all']} episodes)", "", "| failed step (reason) | count |", "|---|---|"]
        md += [f"| {k} | {v} |" for k, v in t["failed_steps"].items()] or ["| (none) | 0 |"]
        md += ["", "| ending other than done | episodes |", "|---|---|"]
        md += [f"| {k} | {v} |" for k, v in t["endings"].items()] or ["| (none) | 0 |"]
        md.append("")
    args.out.with_suffix(".md").write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
