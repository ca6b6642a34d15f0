"""Score named option sets of one perception pipeline on a dataset split (validation by default); one table out.

    .venv/bin/python benchmarks/compare_options.py benchmarks/candidates/apex_readout.yaml \\
        [--data DIR] [--split val] [--limit N] [--only NAME,...] [--option KEY=VALUE ...] [--out STEM] [--no-progress]

The candidates file (YAML):

    pipeline: apex                 # a pipeline registered in workcell.pipelines (apex, dreamup3d, ...)
    data: data/pushing             # dataset directory (--data overrides)
    split: val                     # dataset split (--split overrides)
    limit: 40                      # optional: the first N scenes / videos (--limit overrides)
    description: >                 # optional: what is compared, copied into the table's file
      ...
    columns:                       # optional: label -> a path into metrics.json's "metrics" (dots between keys;
      ARI-FG: segmentation.ari_fg.mean      #   "/items" at the end divides by the number of scenes / videos)
      ID switches per video: tracking.num_switches/items
    candidates:                    # each: a name and the options make_pipeline gets (as `workcell evaluate --option`)
      - name: shipped
        options: {}
      - name: model alone
        options: {readout: masks, readout_size: 0, merge_colour: 0}

Every candidate runs through the evaluator `workcell evaluate` uses (workcell.evaluation.dataset_eval, the pipeline
built by workcell.pipelines.make_pipeline with its options and any --option given here), so a row's figures are
the ones `workcell evaluate DATA --pred PIPELINE --split SPLIT --option ...` prints for it. Writes STEM.json (every
candidate's full metrics) and STEM.md (the table); STEM defaults to benchmarks/results/<candidates file>_<split>.
Nothing is chosen here: the table is for a person to read.
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]

# the columns shown when the candidates file names none, per dataset kind
DEFAULT_COLUMNS: dict[str, dict[str, str]] = {
    "pushing": {
        "ARI-FG": "segmentation.ari_fg.mean",
        "MSC-FG": "segmentation.msc_fg.mean",
        "ARI": "segmentation.ari.mean",
        "MOTA": "tracking.mota",
        "ID switches per video": "tracking.num_switches/items",
    },
    "tabletop": {
        "pose acc@0.5": "pose.acc@0.5",
        "pose mean IoU": "pose.mean_iou",
        "ARI-FG": "segmentation.ari_fg.mean",
        "MSC-FG": "segmentation.msc_fg.mean",
    },
}
DEFAULT_COLUMNS["video3d"] = DEFAULT_COLUMNS["pushing"]


def lookup(metrics: dict[str, Any], path: str, n_items: int) -> float:
    """The figure at ``path`` in a metrics dict (keys joined by dots; a key may hold dots itself, e.g. "acc@0.5");
    "/items" at the end divides it by ``n_items``. NaN where the path leads nowhere."""
    per_item = path.endswith("/items")
    node: Any = metrics
    rest = path[: -len("/items")] if per_item else path
    while rest:
        if isinstance(node, dict) and rest in node:
            node, rest = node[rest], ""
            break
        heads = [i for i, c in enumerate(rest) if c == "."]
        for i in reversed(heads):  # the longest key that matches first
            if isinstance(node, dict) and rest[:i] in node:
                node, rest = node[rest[:i]], rest[i + 1 :]
                break
        else:
            return float("nan")
    if isinstance(node, bool) or not isinstance(node, int | float):
        return float("nan")
    return float(node) / n_items if per_item else float(node)


def load_candidates(path: Path) -> dict[str, Any]:
    """Read and check a candidates file (ConfigError with one line on anything wrong)."""
    import yaml

    from workcell.errors import ConfigError

    try:
        spec = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: not a readable YAML file ({exc})") from exc
    if not isinstance(spec, dict) or not isinstance(spec.get("pipeline"), str):
        raise ConfigError(f"{path}: expected a mapping with 'pipeline' and 'candidates'")
    cands = spec.get("candidates")
    if not isinstance(cands, list) or not cands:
        raise ConfigError(f"{path}: 'candidates' must be a non-empty list")
    names = []
    for i, c in enumerate(cands):
        if not isinstance(c, dict) or not isinstance(c.get("name"), str) or not isinstance(c.get("options", {}), dict):
            raise ConfigError(f"{path}: candidate {i + 1} needs a 'name' and an 'options' mapping")
        c.setdefault("options", {})
        names.append(c["name"])
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: candidate names must differ ({', '.join(names)})")
    cols = spec.get("columns")
    if cols is not None and not (isinstance(cols, dict) and all(isinstance(v, str) for v in cols.values())):
        raise ConfigError(f"{path}: 'columns' must map labels to metric paths")
    return spec


def _option_text(options: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in options.items()) or "(none)"


def evaluate_command(data: Path, pipeline: str, split: str, limit: int | None, options: dict[str, Any]) -> str:
    """The `workcell evaluate` command line that scores one candidate alone."""
    parts = ["workcell", "evaluate", str(data), "--pred", pipeline, "--split", split]
    if limit is not None:
        parts += ["--limit", str(limit)]
    for k, v in options.items():
        parts += ["--option", f"{k}={json.dumps(v)}"]
    return " ".join(shlex.quote(p) for p in parts)


def markdown(doc: dict[str, Any], columns: dict[str, str]) -> str:
    n = doc["n_items"]
    lines = [f"# {doc['name']}: {doc['pipeline']} on {doc['data']}/{doc['split']} ({n} items)", ""]
    if doc.get("description"):
        lines += [doc["description"].strip(), ""]
    lines += [
        f"Command: `{doc['command']}`",
        "",
        "| candidate | options | " + " | ".join(columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    for c in doc["candidates"]:
        vals = [f"{lookup(c['metrics'], p, n):.3f}" for p in columns.values()]
        lines.append(f"| {c['name']} | {_option_text(c['options'])} | " + " | ".join(vals) + " |")
    lines += [
        "",
        "Columns: " + "; ".join(f"{k} = `{v}` of metrics.json" for k, v in columns.items()) + ".",
        "Each row alone: " + "; ".join(f"{c['name']}: `{c['evaluate']}`" for c in doc["candidates"]) + ".",
        "",
    ]
    return "\n".join(lines)


def _plain(value: Any) -> Any:
    """JSON for the numpy values in an evaluator's metrics."""
    return value.tolist() if hasattr(value, "tolist") else float(value)


def run(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="benchmarks/compare_options.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("candidates", type=Path, help="candidates file (YAML), e.g. benchmarks/candidates/apex_readout.yaml")
    p.add_argument("--data", type=Path, default=None, help="dataset directory (default: the file's 'data')")
    p.add_argument("--split", default=None, help="split (default: the file's 'split', else val)")
    p.add_argument(
        "--limit", type=int, default=None, help="first N scenes / videos (default: the file's 'limit', else all)"
    )
    p.add_argument("--only", default=None, help="comma-separated candidate names to run (default: all)")
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option (JSON value) given to every candidate, e.g. checkpoint=runs/x/best.pt; repeatable",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="result stem: STEM.json, STEM.md (default: benchmarks/results/<candidates file>_<split>)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = p.parse_args(argv)

    from workcell.datasets.loader import load_split
    from workcell.errors import ConfigError, DatasetError
    from workcell.evaluation.cli import parse_options
    from workcell.evaluation.dataset_eval import EVALUATORS, EvalOptions
    from workcell.evaluation.report import now_utc
    from workcell.pipelines import make_pipeline

    spec = load_candidates(args.candidates)
    data = args.data or Path(spec.get("data", ""))
    if not str(data):
        raise ConfigError(f"{args.candidates}: no 'data' in the file and no --data")
    data = data if data.is_absolute() or data.exists() else REPO / data
    split = args.split or spec.get("split", "val")
    limit = args.limit if args.limit is not None else spec.get("limit")
    cands = spec["candidates"]
    if args.only:
        want = args.only.split(",")
        missing = sorted(set(want) - {c["name"] for c in cands})
        if missing:
            raise ConfigError(f"--only: no candidate named {', '.join(missing)} in {args.candidates}")
        cands = [c for c in cands if c["name"] in want]
    common = parse_options(args.option)
    ds = load_split(data, split, limit=limit)
    if ds.kind not in EVALUATORS:
        raise DatasetError(f"no evaluator for dataset kind {ds.kind!r}")
    columns = spec.get("columns") or DEFAULT_COLUMNS.get(ds.kind)
    if not columns:
        raise ConfigError(f"{args.candidates}: name the 'columns' to show (no defaults for {ds.kind!r} datasets)")
    name = args.candidates.stem
    out = args.out or REPO / "benchmarks" / "results" / f"{name}_{split}"
    pipeline_name = spec["pipeline"]
    rows = []
    for c in cands:
        options = {**c["options"], **common}
        pipeline = make_pipeline(pipeline_name, **options)  # an option the pipeline refuses stops here, before scoring
        print(f"{c['name']}: {_option_text(options)}", flush=True)
        result = EVALUATORS[ds.kind](ds, pipeline, EvalOptions(figures=0, progress=not args.no_progress))
        rows.append(
            {
                "name": c["name"],
                "options": options,
                "metrics": result.metrics,
                "evaluate": evaluate_command(data, pipeline_name, split, limit, options),
            }
        )
        print("  " + ", ".join(f"{k} {lookup(result.metrics, v, len(ds)):.3f}" for k, v in columns.items()), flush=True)
    doc = {
        "name": name,
        "description": spec.get("description", ""),
        "command": "python benchmarks/compare_options.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:])),
        "candidates_file": str(args.candidates),
        "pipeline": pipeline_name,
        "data": str(data.relative_to(REPO)) if data.is_relative_to(REPO) else str(data),
        "split": split,
        "limit": limit,
        "n_items": len(ds),
        "dataset_kind": ds.kind,
        "date_utc": now_utc(),
        "host": platform.node(),
        "columns": columns,
        "candidates": rows,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(doc, indent=2, default=_plain) + "\n")
    out.with_suffix(".md").write_text(markdown(doc, columns))
    print(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.json')}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from workcell.errors import WorkcellError

    try:
        return run(argv)
    except WorkcellError as exc:
        print(f"compare_options: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
