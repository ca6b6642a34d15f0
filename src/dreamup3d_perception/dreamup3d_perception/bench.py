"""DreamUp3D latency benchmark: 640x480 RGB-D frame in -> SceneEstimate (masks, boxes, latents) out.

    workcell bench dreamup3d [--frames 30] [--mode dreamup3d|obpose] [--threads 1] [--checkpoint CKPT]
                             [--data data/clutter --split val]

Frames are rendered by sim_bridge.core (test-range seeds, front camera of the tabletop data, D435
intrinsics at 640x480, depth noise on) before timing, or, with ``--data``, read from view 0 of a
dataset split's first scenes (e.g. the 640x480 ``clutter`` scenes); each frame is then processed by the
pipeline and the wall time of ``process`` is recorded (preprocessing, network, box search, pixel labelling).
Writes benchmarks/results/dreamup3d_latency[_<preset>][_<data kind>][_obpose].json and .md. The bar:
median <= 0.15 s at 640x480 on one thread.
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
BAR_S = 0.15  # median seconds per 640x480 frame on one thread (issue 28)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=int, default=30, help="frames to time (default 30)")
    p.add_argument("--scenes", type=int, default=6, help="distinct scenes (default 6)")
    p.add_argument("--mode", default="dreamup3d", choices=("dreamup3d", "obpose"))
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--checkpoint", default=None, help="model.pt (default: models/dreamup3d_cpu)")
    p.add_argument("--data", default=None, help="time view 0 of this dataset's scenes instead of rendered frames")
    p.add_argument("--split", default="val", help="split of --data (default val)")
    p.add_argument("--out", default=str(RESULTS), help="results directory")


def run(args: argparse.Namespace) -> int:
    from workcell.pipelines import make_pipeline

    frames = []
    if args.data:
        from dreamup3d_perception.data import scene_files, view_frame
        from workcell.datasets.loader import ROBOT_KEYS

        for f in scene_files(args.data, args.split)[: args.scenes]:
            with np.load(f, allow_pickle=False) as z:  # the robot's joint state too, where the file records it
                keys = ("rgb", "depth", "K", "T_world_camera", *ROBOT_KEYS)
                fr = view_frame({k: z[k] for k in keys if k in z.files}, 0)
            frames += [fr] * max(1, args.frames // args.scenes)
    else:
        from sim_bridge.core import CameraConfig, SimConfig, Workcell

        cam = CameraConfig.d435(640, 480).look_at((0.62, 0.0, 0.50), (0.0, 0.0, 0.03))
        with Workcell(SimConfig(seed=0)) as wc:
            for i in range(args.scenes):
                wc.reset(seed=2_000_500 + i, n_objects=2 + i % 3, object_set="train")
                for _ in range(max(1, args.frames // args.scenes)):
                    frames.append(wc.render(camera=cam, noise=True).frame)
    pipe = make_pipeline(args.mode, checkpoint=args.checkpoint, threads=args.threads)
    preset = pipe.model.cfg.preset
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
    H, W = frames[0].depth.shape
    result = {
        "bench": "dreamup3d_latency",
        "mode": args.mode,
        "frames": len(t),
        "resolution": f"{W}x{H}",
        "preset": preset,
        "data": f"{args.data}/{args.split}" if args.data else "rendered tabletop frames, 2-4 objects",
        "median_s": float(np.median(t)),
        "mean_s": float(t.mean()),
        "p90_s": float(np.percentile(t, 90)),
        "max_s": float(t.max()),
        "bar_median_s": BAR_S,
        "meets_bar": bool(np.median(t) <= BAR_S),
        "stages_median_s": {k: float(np.median(v)) for k, v in stages.items()},
        "threads": args.threads,
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "load_average_1_5_15": [round(x, 2) for x in load],
        "thesis": "0.24 s per frame on an RTX 3090 (Table 6.1)",
        "command": f"workcell bench dreamup3d --frames {args.frames} --mode {args.mode} --threads {args.threads}"
        + (f" --checkpoint {args.checkpoint}" if args.checkpoint else "")
        + (f" --data {args.data} --split {args.split}" if args.data else ""),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = "dreamup3d_latency" + ("" if preset == "cpu" else f"_{preset}")
    name += f"_{Path(args.data).name}" if args.data else ""
    name += "" if args.mode == "dreamup3d" else "_obpose"
    (out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    md = [
        f"# DreamUp3D latency ({args.mode}, preset {preset}, {W}x{H}, {len(t)} frames, {args.threads} thread(s))",
        "",
        f"Frames: {result['data']}.",
        "",
        "| statistic | seconds |",
        "|---|---|",
    ]
    md += [f"| {k} | {result[k]:.3f} |" for k in ("median_s", "mean_s", "p90_s", "max_s")]
    md += ["", "| stage | median s |", "|---|---|"] + [
        f"| {k} | {v:.3f} |" for k, v in result["stages_median_s"].items()
    ]
    md += [
        "",
        f"Bar: median <= {BAR_S} s -> {'met' if result['meets_bar'] else 'NOT met'}. Thesis: {result['thesis']}.",
        f"Load average during the run: {result['load_average_1_5_15']} on {result['cpus']} CPUs (shared machine).",
        f"Command: `{result['command']}`",
        "",
    ]
    (out / f"{name}.md").write_text("\n".join(md))
    print(json.dumps(result, indent=2))
    return 0
