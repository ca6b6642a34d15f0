"""DreamUp3D latency benchmark: 640x480 RGB-D frame in -> SceneEstimate (masks, boxes, latents) out.

    workcell bench dreamup3d [--frames 30] [--mode dreamup3d|obpose] [--threads 1]

Frames are rendered by sim_bridge.core (test-range seeds, front camera of the tabletop data, D435
intrinsics at 640x480, depth noise on) before timing; each frame is then processed by the pipeline and
the wall time of ``process`` is recorded (preprocessing, network, box search, pixel labelling).
Writes benchmarks/results/dreamup3d_latency.json and .md. The bar: median <= 0.25 s on this machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

RESULTS = Path(__file__).resolve().parents[3] / "benchmarks" / "results"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=int, default=30, help="frames to time (default 30)")
    p.add_argument("--scenes", type=int, default=6, help="distinct scenes (default 6)")
    p.add_argument("--mode", default="dreamup3d", choices=("dreamup3d", "obpose"))
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--checkpoint", default=None, help="model.pt (default: models/dreamup3d_cpu)")
    p.add_argument("--out", default=str(RESULTS), help="results directory")


def run(args: argparse.Namespace) -> int:
    from sim_bridge.core import CameraConfig, SimConfig, Workcell
    from workcell.pipelines import make_pipeline

    cam = CameraConfig.d435(640, 480).look_at((0.62, 0.0, 0.50), (0.0, 0.0, 0.03))
    frames = []
    with Workcell(SimConfig(seed=0)) as wc:
        for i in range(args.scenes):
            wc.reset(seed=2_000_500 + i, n_objects=2 + i % 3, object_set="train")
            for _ in range(max(1, args.frames // args.scenes)):
                frames.append(wc.render(camera=cam, noise=True).frame)
    pipe = make_pipeline(args.mode, checkpoint=args.checkpoint, threads=args.threads)
    pipe.process(frames[0])  # warm-up (allocations, grid caches)
    times, stages = [], {}
    for fr in tqdm(frames, desc=f"bench {args.mode}"):
        t0 = time.perf_counter()
        est = pipe.process(fr)
        times.append(time.perf_counter() - t0)
        for k, v in est.timings.items():
            stages.setdefault(k, []).append(v)
    t = np.array(times)
    load = os.getloadavg()
    result = {
        "bench": "dreamup3d_latency", "mode": args.mode, "frames": len(t), "resolution": "640x480",
        "median_s": float(np.median(t)), "mean_s": float(t.mean()), "p90_s": float(np.percentile(t, 90)),
        "max_s": float(t.max()), "bar_median_s": 0.25, "meets_bar": bool(np.median(t) <= 0.25),
        "stages_median_s": {k: float(np.median(v)) for k, v in stages.items()},
        "threads": args.threads, "machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
        "load_average_1_5_15": [round(x, 2) for x in load],
        "thesis": "0.24 s per frame on an RTX 3090 (Table 6.1)",
        "command": f"workcell bench dreamup3d --frames {args.frames} --mode {args.mode} --threads {args.threads}",
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = "dreamup3d_latency" if args.mode == "dreamup3d" else "dreamup3d_latency_obpose"
    (out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    md = [f"# DreamUp3D latency ({args.mode}, 640x480, {len(t)} frames, {args.threads} thread(s))", "",
          "| statistic | seconds |", "|---|---|"]
    md += [f"| {k} | {result[k]:.3f} |" for k in ("median_s", "mean_s", "p90_s", "max_s")]
    md += ["", "| stage | median s |", "|---|---|"] + [f"| {k} | {v:.3f} |" for k, v in result["stages_median_s"].items()]
    md += ["", f"Bar: median <= 0.25 s -> {'met' if result['meets_bar'] else 'NOT met'}. Thesis: {result['thesis']}.",
           f"Load average during the run: {result['load_average_1_5_15']} on {result['cpus']} CPUs (shared machine).",
           f"Command: `{result['command']}`", ""]
    (out / f"{name}.md").write_text("\n".join(md))
    print(json.dumps(result, indent=2))
    return 0
