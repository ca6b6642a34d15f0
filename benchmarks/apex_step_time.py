"""Seconds per APEX training step on this machine, by arithmetic and a few speed-ups.

    .venv/bin/python benchmarks/apex_step_time.py [--variants fp32,bf16,fp32_threads2,channels_last,compile] \
        [--steps 10] [--warmup 3] [--out benchmarks/results/apex_step_time]

One step = forward over a clip + backward + Adam, for the shipped model's configuration (models/apex_cpu, the
`cpu` preset: residual propagation, presence by mask mass, 8 carried slots, boxes of at most 0.3, inclusive
KL; fresh weights) at batch 4 x 5 frames of 64x64, on random frames (the cost does not depend on the pixels: the slot count is fixed). Variants:
`fp32` and `bf16` (autocast forced on or off whatever the CPU has, `WORKCELL_BF16`), `fp32_threads2` (two torch
threads), `channels_last` (the model's memory format), `compile` (`torch.compile` of the encoder, the glimpse
encoders, the decoder and the background; its compile time is reported apart). Every variant but
`fp32_threads2` uses one thread. `fp32_128` and `fp32_128_threads2`: the same configuration at the thesis's 128x128
(feature map 32x32), with one and two threads: what a 128x128 `cpu` preset would cost. Every row also
times inference (`Apex.infer`, batch 1, a 20-frame clip, after one warm-up clip): milliseconds per frame of the
model alone, without the label readout (the node's frame rate is `workcell bench apex`). Writes OUT.json and OUT.md with the median over the timed steps, the CPU model
and whether it has bf16 kernels (`workcell.numerics`). Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
VARIANTS = ("fp32", "bf16", "fp32_threads2", "channels_last", "compile", "fp32_128", "fp32_128_threads2")
COMPILED = ("encoder", "glimpse_enc", "prop_enc", "decoder", "background")
SHIPPED = REPO / "models" / "apex_cpu" / "model.pt"  # its configuration is timed, with fresh weights


def time_variant(variant: str, steps: int, warmup: int) -> dict:
    """Median seconds per training step of one variant (module docstring); a fresh model each time."""
    from dataclasses import replace

    from apex_tracker.checkpoint import load_model
    from apex_tracker.model import Apex
    from workcell import numerics

    threads = 2 if variant.endswith("threads2") else 1
    torch.set_num_threads(threads)
    os.environ[numerics.BF16_ENV] = "on" if variant == "bf16" else "off"
    numerics.bf16_mode.cache_clear()
    torch.manual_seed(0)
    shipped = load_model(SHIPPED).cfg
    size = 128 if variant.startswith("fp32_128") else shipped.image_size
    cfg = replace(shipped, bf16=True, threads=threads, image_size=size).validate()
    model = Apex(cfg).train()
    if variant == "channels_last":
        model = model.to(memory_format=torch.channels_last)
    x = torch.rand(cfg.batch_size, cfg.seq_len, 3, cfg.image_size, cfg.image_size)
    if variant == "compile":
        for name in COMPILED:
            setattr(model, name, torch.compile(getattr(model, name), dynamic=False))
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    times = []
    for _ in tqdm(range(warmup + steps), desc=variant, leave=False):
        t = time.perf_counter()
        terms = model(x, tau=1.0)
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        opt.step()
        times.append(time.perf_counter() - t)
    model.eval()
    clip = torch.rand(1, 20, 3, cfg.image_size, cfg.image_size)
    with torch.no_grad():
        model.infer(clip)  # warm-up
        t = time.perf_counter()
        model.infer(clip)
        infer_ms = (time.perf_counter() - t) / clip.shape[1] * 1e3
    return {"variant": variant, "threads": threads, "image_size": cfg.image_size,
            "seconds_per_step_median": float(np.median(times[warmup:])), "first_step_s": float(times[0]),
            "infer_ms_per_frame": float(infer_ms), "steps": steps, "warmup": warmup}



def main(argv: list[str] | None = None) -> int:
    from workcell.paths import repo_relative

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated: {', '.join(VARIANTS)}")
    p.add_argument("--steps", type=int, default=10, help="timed steps per variant (after the warm-up)")
    p.add_argument("--warmup", type=int, default=3, help="untimed steps first (the compile variant compiles in them)")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "apex_step_time", help="OUT.json / OUT.md")
    args = p.parse_args(argv)
    variants = [v for v in args.variants.split(",") if v]
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown:
        p.error(f"unknown variants {unknown}; known: {', '.join(VARIANTS)}")
    from workcell import numerics

    env, threads = os.environ.get(numerics.BF16_ENV), torch.get_num_threads()
    try:
        rows = [time_variant(v, args.steps, args.warmup) for v in variants]
    finally:  # leave the process's bf16 mode and thread count as they were
        torch.set_num_threads(threads)
        if env is None:
            os.environ.pop(numerics.BF16_ENV, None)
        else:
            os.environ[numerics.BF16_ENV] = env
        numerics.bf16_mode.cache_clear()
    res = {"cpu": numerics.cpu_model(), "bf16_kernels": numerics.native_bf16("cpu"), "cores": os.cpu_count(),
           "torch": torch.__version__, "config": str(SHIPPED.relative_to(REPO)), "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(res, indent=2) + "\n")
    base = next((r["seconds_per_step_median"] for r in rows if r["variant"] == "fp32"), None)
    default_out = REPO / "benchmarks" / "results" / "apex_step_time"
    out_arg = "" if args.out.resolve() == default_out else f" --out {repo_relative(args.out)}"
    md = ["# APEX training step time", "",
          f"Command: `python benchmarks/apex_step_time.py --variants {','.join(variants)} --steps {args.steps} "
          f"--warmup {args.warmup}{out_arg}`. CPU: {res['cpu']}, {res['cores']} cores, bf16 kernels: "
          f"{'yes' if res['bf16_kernels'] else 'no'}; torch {torch.__version__}. The shipped stage-2 configuration, "
          "batch 4 x 5 frames (64x64 unless the row says 128).", "",
          "| variant | size | threads | s / step (median) | vs fp32 | first step (s) | inference, ms / frame (model alone) |",
          "|---|---|---|---|---|---|---|"]
    for r in rows:
        rel = "" if base is None else f"{r['seconds_per_step_median'] / base:.2f}x"
        md.append(f"| {r['variant']} | {r['image_size']} | {r['threads']} | {r['seconds_per_step_median']:.3f} | {rel} | "
                  f"{r['first_step_s']:.1f} | {r['infer_ms_per_frame']:.1f} |")
    args.out.with_suffix(".md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
