"""Rearrangement benchmark (thesis ch. 4.4.3, Table 4.4): the two-, three- and four-object tasks.

Every episode builds a random goal layout, parses its camera frame with the chosen perception
into the goal, builds a random start layout of the same objects, and runs the heuristic planner
in-process against the simulator (sim_bridge.core, no DDS). The figure is the thesis's: mean and
standard deviation over all objects of all episodes of the final planar distance of each object
to its goal position (ground truth), with a fixed 1 m penalty for an object off the table.
The "oracle" row feeds the planner ground-truth poses and identities, so planner errors and
perception errors can be told apart. Episode seeds are held out (test range, see tasks.py).

Writes benchmarks/results/rearrange.json and rearrange.md; rows of perceptions not run this time
are kept from the previous file (each row says the command and date that produced it).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from rearrange_planner.config import PlannerConfig, ToleranceConfig
from rearrange_planner.tasks import task_for_objects
from workcell.errors import ConfigError, WorkcellError

DEFAULT_OUT = Path("benchmarks/results/rearrange")
PERCEPTIONS = ("oracle", "geometric", "dreamup3d", "obpose", "apex")

# thesis Table 4.4: mean +- std of the object distance to the goal (m), 2 / 3 / 4 objects
THESIS_TABLE_4_4 = {
    "SPACE": [(0.07, 0.16), (0.23, 0.25), (0.23, 0.20)],
    "SCALOR": [(0.22, 0.17), (0.15, 0.17), (0.18, 0.21)],
    "G-SWM": [(0.02, 0.09), (0.04, 0.12), (0.25, 0.21)],
    "APEX": [(0.04, 0.10), (0.06, 0.13), (0.09, 0.18)],
}
BARS = {"dreamup3d": 0.05, "oracle": 0.02}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--objects", default="2,3,4", help="comma-separated object counts (tasks), default 2,3,4")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per task (default 20)")
    parser.add_argument("--perception", default="oracle",
                        help=f"comma-separated perceptions: {', '.join(PERCEPTIONS)} (default oracle)")
    parser.add_argument("--first-episode", type=int, default=0, help="index of the first episode (seed block offset)")
    parser.add_argument("--max-steps", type=int, default=0, help="step budget per episode (0: 3 x objects + 2)")
    parser.add_argument("--checkpoint", default="", help="checkpoint for the learned perception (default: shipped)")
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="output path without suffix (.json and .md are written)")
    parser.add_argument("--no-merge", action="store_true", help="do not keep rows of other perceptions from the old file")


def _make_pipeline(name: str, checkpoint: str):  # noqa: ANN202
    from workcell.pipelines import make_pipeline

    opts = {"checkpoint": checkpoint} if checkpoint else {}
    return make_pipeline(name, **opts)


def run_row(perception: str, counts: list[int], episodes: int, first: int, config: PlannerConfig,
            checkpoint: str = "") -> dict:
    """Run every task with one perception; returns the row of the results file."""
    from tqdm import tqdm

    from rearrange_planner.sim import run_episode
    from sim_bridge.core import SimConfig, Workcell

    pipeline = None if perception == "oracle" else _make_pipeline(perception, checkpoint)
    row: dict = {"perception": perception, "tasks": {}}
    with Workcell(SimConfig()) as wc:
        for n in counts:
            task = task_for_objects(n)
            errs, succ, steps, secs, statuses, seeds, yaw_errs, per_ep = [], [], [], [], {}, [], [], []
            bar = tqdm(range(first, first + episodes), desc=f"{perception} {task.name}", unit="ep", file=sys.stderr)
            for i in bar:
                seed = task.episode_seed(i)
                try:
                    ep = run_episode(wc, task, seed, perception, config, pipeline)
                except WorkcellError as exc:
                    statuses["error"] = statuses.get("error", 0) + 1
                    print(f"  episode seed {seed}: {exc}", file=sys.stderr)
                    continue
                seeds.append(seed)
                errs += ep.errors.tolist()
                yaw_errs += [o.yaw_error_rad for o in ep.objects]
                succ.append(all(o.success for o in ep.objects))
                steps.append(len(ep.result.steps))
                secs.append(ep.seconds)
                statuses[ep.result.status] = statuses.get(ep.result.status, 0) + 1
                per_ep.append({"seed": seed, "status": ep.result.status, "message": ep.result.message,
                               "errors_m": {o.name: round(o.error_m, 4) for o in ep.objects},
                               "steps": [f"{r.action.kind.value} {r.object_id}: "
                                         f"{'ok' if r.outcome and r.outcome.success else 'failed ' + (f'{r.outcome.failure} ({r.outcome.message})' if r.outcome else '')}"
                                         for r in ep.result.steps]})
                bar.set_postfix(mean_m=f"{np.mean(errs):.3f}")
            e = np.array(errs, float)
            row["tasks"][task.name] = {
                "n_objects": n, "objects": list(task.objects), "episodes": len(seeds), "seeds": seeds,
                "mean_m": float(e.mean()) if e.size else math.nan, "std_m": float(e.std()) if e.size else math.nan,
                "median_m": float(np.median(e)) if e.size else math.nan,
                "penalised": int(np.sum(e >= 1.0)),
                "episode_success": float(np.mean(succ)) if succ else math.nan,
                "mean_yaw_error_deg": float(np.degrees(np.mean(yaw_errs))) if yaw_errs else math.nan,
                "mean_steps": float(np.mean(steps)) if steps else math.nan,
                "seconds_per_episode": float(np.mean(secs)) if secs else math.nan,
                "status": statuses,
                "per_episode": per_ep,
            }
    return row


def _fmt(mean: float, std: float) -> str:
    return "n/a" if not math.isfinite(mean) else f"{mean:.3f} ± {std:.3f}"


def write_markdown(results: dict, path: Path) -> None:
    names = ["two_objects", "three_objects", "four_objects"]
    lines = [
        "# Rearrangement benchmark (thesis Table 4.4)",
        "",
        "Mean ± std over all objects of all episodes of the final planar distance of each object to its",
        "goal position (metres, ground truth), 1 m penalty for an object off the table. Held-out episode",
        "seeds (test range). Produced by `workcell bench rearrange`; each row names its command below.",
        "",
        "| perception | two objects | three objects | four objects | episodes / task | episode success (all within tol.) |",
        "|---|---|---|---|---|---|",
    ]
    for r in results["rows"]:
        t = r["tasks"]
        cells = [_fmt(t[n]["mean_m"], t[n]["std_m"]) if n in t else "not run" for n in names]
        eps = "/".join(str(t[n]["episodes"]) for n in names if n in t)
        sr = "/".join(f"{t[n]['episode_success']:.2f}" for n in names if n in t)
        lines.append(f"| ours, {r['perception']} | {' | '.join(cells)} | {eps} | {sr} |")
    for name, vals in THESIS_TABLE_4_4.items():
        lines.append(f"| thesis, {name} | {' | '.join(f'{m:.2f} ± {s:.2f}' for m, s in vals)} | 150 | |")
    lines += ["", "Bars: DreamUp3D perception mean <= 0.05 m on every task (20 episodes per task); oracle <= 0.02 m.", ""]
    for r in results["rows"]:
        lines.append(f"## {r['perception']}")
        lines.append(f"- command: `{r['command']}` ({r['date']}, {r['wall_s']:.0f} s wall)")
        for n, t in r["tasks"].items():
            lines.append(f"- {n} ({', '.join(t['objects'])}): median {t['median_m']:.3f} m, penalised {t['penalised']}, "
                         f"mean yaw error {t['mean_yaw_error_deg']:.1f} deg, mean steps {t['mean_steps']:.1f}, "
                         f"{t['seconds_per_episode']:.1f} s/episode, end states {t['status']}")
        if r.get("bar") is not None:
            ok = all(t["mean_m"] <= r["bar"] for t in r["tasks"].values())
            lines.append(f"- bar mean <= {r['bar']} m: {'met' if ok else 'NOT met'}")
        lines.append("")
    lines.append(f"Machine: {results['machine']}")
    path.write_text("\n".join(lines) + "\n")


def run(args: argparse.Namespace) -> int:
    try:
        counts = [int(c) for c in str(args.objects).split(",") if c.strip()]
    except ValueError:
        raise ConfigError(f"--objects must be comma-separated integers, got {args.objects!r}") from None
    for n in counts:
        task_for_objects(n)
    perceptions = [p.strip() for p in str(args.perception).split(",") if p.strip()]
    for p in perceptions:
        if p not in PERCEPTIONS:
            raise ConfigError(f"unknown perception {p!r}; known: {', '.join(PERCEPTIONS)}")
    if args.episodes < 1:
        raise ConfigError("--episodes must be >= 1")
    config = PlannerConfig(tolerance=ToleranceConfig(), max_steps=args.max_steps)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out.with_suffix(".json"), out.with_suffix(".md")
    old_rows = []
    if json_path.exists() and not args.no_merge:
        try:
            old_rows = json.loads(json_path.read_text()).get("rows", [])
        except (OSError, ValueError):
            old_rows = []
    command = "workcell bench rearrange " + " ".join(shlex.quote(a) for a in sys.argv[3:]) if len(sys.argv) > 3 else \
        f"workcell bench rearrange --objects {args.objects} --episodes {args.episodes} --perception {args.perception}"
    rows = []
    for p in perceptions:
        t0 = time.time()
        row = run_row(p, counts, args.episodes, args.first_episode, config, args.checkpoint)
        row.update(command=command, date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), wall_s=time.time() - t0,
                   bar=BARS.get(p))
        rows.append(row)
        for name, t in row["tasks"].items():
            print(f"{p:>10} {name:>14}: {_fmt(t['mean_m'], t['std_m'])} m over {t['episodes']} episodes "
                  f"(success {t['episode_success']:.2f}, {t['seconds_per_episode']:.1f} s/episode)")
    kept = [r for r in old_rows if r.get("perception") not in perceptions]
    order = {p: i for i, p in enumerate(PERCEPTIONS)}
    results = {
        "benchmark": "rearrange", "metric": "final planar distance to goal per object (m), 1 m off-table penalty",
        "thesis_table_4_4": THESIS_TABLE_4_4,
        "machine": f"{platform.machine()} {platform.processor() or ''} {platform.python_version()}".strip(),
        "rows": sorted(kept + rows, key=lambda r: order.get(r["perception"], 99)),
    }
    json_path.write_text(json.dumps(results, indent=1))
    write_markdown(results, md_path)
    print(f"wrote {json_path} and {md_path}")
    return 0
