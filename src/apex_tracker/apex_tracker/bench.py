"""APEX frame rate on this machine: the full pipeline (resize + one recurrent step + masks + records)
on 128x128 colour frames (the pushing data's size), at the model's trained resolution.

  workcell bench apex [--checkpoint models/apex_cpu/model.pt] [--frames 200] [--threads 1]

Writes benchmarks/results/apex_fps.json and .md (bar: >= 20 frames per second).
Compute does not depend on the weights (the number of slots is fixed), so without a checkpoint
the preset's architecture with random weights is timed and the file says so.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from apex_tracker.checkpoint import INFERENCE_FIELDS, load_model, set_inference_options
from apex_tracker.config import PRESETS
from apex_tracker.data import synthetic_video
from apex_tracker.model import Apex
from apex_tracker.pipeline import DEFAULT_CHECKPOINT, REPO_ROOT, ApexPipeline
from workcell.numerics import bf16_autocast, cpu_model, native_bf16
from workcell.paths import repo_relative
from workcell.records import CameraModel, RGBDFrame

BAR_FPS = 20.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT, help="model.pt to time")
    p.add_argument("--config", default="cpu", choices=sorted(PRESETS), help="preset when no checkpoint exists")
    p.add_argument("--frames", type=int, default=200, help="frames to time (after 10 warm-up frames)")
    p.add_argument("--input-size", type=int, default=128, help="side of the input colour frames")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--out", type=Path, default=REPO_ROOT / "benchmarks" / "results", help="results directory")
    p.add_argument("--name", default="apex_fps", help="result file stem (default: apex_fps)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override an inference option of the checkpoint (repeatable), e.g. --set readout=masks")


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(args.threads)
    if args.checkpoint.exists():
        model, weights = load_model(args.checkpoint), repo_relative(args.checkpoint)
    else:
        model, weights = Apex(PRESETS[args.config]).eval(), f"random init of preset {args.config!r} (no checkpoint)"
    set_inference_options(model, args.set)
    pipe = ApexPipeline(model)
    S = args.input_size
    video = synthetic_video(0, S, T=20)
    cam = CameraModel(S, S, np.array([[S, 0, S / 2], [0, S, S / 2], [0, 0, 1.0]]))
    frames = [RGBDFrame(video.rgb[t % 20], np.zeros((S, S), np.float32), cam, None, t) for t in range(args.frames + 10)]
    times, model_times, cpu_times = [], [], []
    for i, f in enumerate(tqdm(frames, desc="apex bench")):
        if i % 20 == 0:
            pipe.reset()  # a new 20-frame video, as in the pushing data
        t0, c0 = time.perf_counter(), time.process_time()
        est = pipe.process(f)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        if i >= 10:
            times.append(dt)
            cpu_times.append(dc)
            model_times.append(est.timings["model"])
    t = np.array(times)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    res = {
        "name": args.name,
        "options": {k: getattr(model.cfg, k) for k in INFERENCE_FIELDS},
        "what": "ApexPipeline.process per frame: resize + one APEX step + argmax masks + records",
        "weights": weights,
        "model_resolution": model.cfg.image_size,
        "input_size": S,
        "threads": args.threads,
        "frames": len(t),
        "fps_mean": float(1.0 / t.mean()),
        "fps_median": float(1.0 / np.median(t)),
        "latency_ms_median": float(1e3 * np.median(t)),
        "latency_ms_p95": float(1e3 * np.percentile(t, 95)),
        "model_ms_median": float(1e3 * np.median(model_times)),
        # CPU time of this process per frame: what the pipeline costs when it has its cores to itself
        "cpu_ms_per_frame_median": float(1e3 * np.median(cpu_times)),
        "fps_cpu_time": float(1.0 / np.median(cpu_times)),
        "bar_fps": BAR_FPS,
        "meets_bar": bool(1.0 / np.median(t) >= BAR_FPS),
        "machine": f"{cpu_model()} ({platform.machine()}), {os.cpu_count()} cores, load average {load:.2f} at the end",
        "torch": torch.__version__,
        "bf16": bf16_autocast(model.cfg.bf16, "cpu"),  # what ran (workcell.numerics): the config's request, if native
        "bf16_requested": model.cfg.bf16,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.name}.json").write_text(json.dumps(res, indent=2) + "\n")
    md = [
        "# APEX frame rate",
        "",
        f"Command: `workcell bench apex --threads {args.threads} --frames {args.frames}"
        + "".join(f" --set {o}" for o in args.set) + ("" if args.name == "apex_fps" else f" --name {args.name}")
        + f"`; weights: {weights}; inference options: "
        + ", ".join(f"{k} {v}" for k, v in res["options"].items()) + ".",
        "",
        "| model resolution | input | threads | fps wall (median) | fps wall (mean) | latency median / p95 (ms) | model step (ms) | CPU ms / frame | fps from CPU time | bar (wall) |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| {res['model_resolution']}x{res['model_resolution']} | {S}x{S} | {args.threads} | {res['fps_median']:.1f} | "
        f"{res['fps_mean']:.1f} | {res['latency_ms_median']:.1f} / {res['latency_ms_p95']:.1f} | {res['model_ms_median']:.1f} | "
        f"{res['cpu_ms_per_frame_median']:.1f} | {res['fps_cpu_time']:.1f} | >= {BAR_FPS:.0f}: {'met' if res['meets_bar'] else 'NOT met'} |",
        "",
        f"Machine: {res['machine']} (shared with other jobs; torch {torch.__version__}); bf16 autocast "
        f"{'on' if res['bf16'] else 'off'} (native bf16 on this CPU: {'yes' if native_bf16('cpu') else 'no'}).",
        "",
    ]
    (args.out / f"{args.name}.md").write_text("\n".join(md))
    print("\n".join(md))
    return 0
