"""Dataset generation time: 2,000 pushing videos and 2,000 tabletop scenes (bar: under 30 min each).

By default the figures come from the real generation runs, timed by the generator itself and
recorded in each dataset's meta.json (``--from DIR``, repeatable; default data/tabletop and
data/pushing). ``--measure N`` instead generates N scenes of each kind into a temporary
directory now and scales the wall time linearly to 2,000. Writes
benchmarks/results/dataset_generation.json and .md.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

from workcell.datasets.format import read_meta, write_json_atomic
from workcell.errors import DatasetError

TARGET_SCENES = 2000
BAR_S = 30 * 60


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--from",
        dest="sources",
        type=Path,
        action="append",
        default=None,
        help="dataset directory whose meta.json holds timed runs (default: data/tabletop, data/pushing)",
    )
    parser.add_argument("--split", default="train", help="split whose runs to read (default: train)")
    parser.add_argument(
        "--measure",
        type=int,
        default=0,
        metavar="N",
        help="generate N scenes of each kind now instead (and scale to 2,000)",
    )
    parser.add_argument("--workers", type=int, default=2, help="workers for --measure (default 2)")
    parser.add_argument("--kinds", nargs="+", default=["tabletop", "pushing"], help="kinds for --measure")
    parser.add_argument("-o", "--out", type=Path, default=Path("benchmarks/results"), help="results directory")


def _from_meta(root: Path, split: str) -> dict[str, Any]:
    meta = read_meta(root)
    entry = meta["splits"].get(split)
    if not entry or not entry.get("runs"):
        raise DatasetError(f"{root}: no timed runs for split {split!r} in meta.json")
    runs = entry["runs"]
    made = sum(r["generated"] for r in runs)
    wall = sum(r["wall_s"] for r in runs)
    per = wall / made
    cpu_runs = [r for r in runs if "cpu_s" in r]
    cpu_per = sum(r["cpu_s"] for r in cpu_runs) / sum(r["generated"] for r in cpu_runs) if cpu_runs else None
    loads = [r["load_avg_end"][1] for r in runs if "load_avg_end" in r]
    return {
        "kind": meta["kind"],
        "source": f"{root}/meta.json ({split})",
        "scenes_timed": made,
        "wall_s": round(wall, 1),
        "workers": sorted({r["workers"] for r in runs}),
        "s_per_scene_wall": round(per, 4),
        "projected_2000_s": round(per * TARGET_SCENES, 1),
        "complete": entry.get("complete", False),
        "cpu_s_per_scene": round(cpu_per, 4) if cpu_per else None,
        "projected_2000_s_two_free_cores": round(cpu_per * TARGET_SCENES / 2, 1) if cpu_per else None,
        "load_avg_5min_at_end": loads,
        "mb_per_scene": round(entry["bytes"] / max(1, entry["count"]) / 1e6, 3),
        "generator": meta["generator"],
    }


def _measure(kind: str, n: int, workers: int) -> dict[str, Any]:
    from sim_bridge.datasets.generate import GenerateRequest, generate

    with tempfile.TemporaryDirectory(prefix=f"bench_{kind}_") as d:
        t0 = time.perf_counter()
        entry = generate(GenerateRequest(kind, Path(d), "train", n, workers=workers))
        wall = time.perf_counter() - t0
        meta = read_meta(Path(d))
    per = wall / n
    run_ = entry["runs"][-1]
    cpu_per = run_.get("cpu_s", 0.0) / n
    return {
        "cpu_s_per_scene": round(cpu_per, 4),
        "projected_2000_s_two_free_cores": round(cpu_per * TARGET_SCENES / 2, 1),
        "load_avg_5min_at_end": [run_.get("load_avg_end", [0.0, 0.0, 0.0])[1]],
        "kind": kind,
        "source": f"--measure {n} (now, incl. worker start-up)",
        "scenes_timed": n,
        "wall_s": round(wall, 1),
        "workers": [workers],
        "s_per_scene_wall": round(per, 4),
        "projected_2000_s": round(per * TARGET_SCENES, 1),
        "complete": True,
        "mb_per_scene": round(entry["bytes"] / n / 1e6, 3),
        "generator": meta["generator"],
    }


def run(args: argparse.Namespace) -> int:
    rows = []
    if args.measure:
        rows = [_measure(k, args.measure, args.workers) for k in args.kinds]
    else:
        for src in args.sources or ["data/tabletop", "data/pushing"]:
            path, _, split = str(src).partition(":")
            rows.append(_from_meta(Path(path), split or args.split))
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    doc = {
        "benchmark": "dataset_generation",
        "bar": f"{TARGET_SCENES} scenes of each kind in under {BAR_S // 60} min",
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "host": platform.node(),
        "cpus": os.cpu_count(),
        "load_avg_at_report": [round(x, 2) for x in load],
        "results": [{**r, "under_bar": r["projected_2000_s"] < BAR_S} for r in rows],
        "command": "workcell bench dataset" + (f" --measure {args.measure}" if args.measure else ""),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "dataset_generation.json", doc)
    lines = [
        "# Dataset generation time",
        "",
        f"Bar: {doc['bar']}. Host {doc['host']} ({doc['cpus']} CPUs, shared with other jobs; load average "
        f"{doc['load_avg_at_report']} when this report was written). Command: `{doc['command']}`.",
        "",
        "| kind | scenes timed | workers | wall (s) | s/scene (wall) | 2,000 scenes, wall (min) | under 30 min | "
        "CPU s/scene | 2,000 scenes on 2 free cores (min) | load avg (5 min) | MB/scene | source |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["results"]:
        cpu = r.get("cpu_s_per_scene")
        free = r.get("projected_2000_s_two_free_cores")
        loads = ", ".join(f"{x:.1f}" for x in r.get("load_avg_5min_at_end") or []) or "-"
        lines.append(
            f"| {r['kind']} | {r['scenes_timed']} | {','.join(map(str, r['workers']))} | {r['wall_s']:.0f} | "
            f"{r['s_per_scene_wall']:.3f} | {r['projected_2000_s'] / 60:.1f} | {'yes' if r['under_bar'] else 'NO'} | "
            f"{cpu if cpu is not None else '-'} | {f'{free / 60:.1f}' if free is not None else '-'} | {loads} | "
            f"{r['mb_per_scene']:.2f} | {r['source']} |"
        )
    lines += [
        "",
        "Reference (../shared/reference/cpu-budget.md, an idle machine): 2,000 static 128x128 scenes with "
        "one view 43 s with two processes; 2,000 pushing episodes about 10 min with two processes. Our "
        "tabletop scenes have 4 views and 2,048 surface points per object.",
    ]
    (args.out / "dataset_generation.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0
