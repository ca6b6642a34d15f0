"""Train the DreamUp3D / ObPose model (unsupervised: no masks, poses or labels are read).

    workcell train dreamup3d --config cpu --data data/tabletop --out runs/dreamup3d_cpu [--resume] [--max-minutes 90]

Seeded; a tqdm progress bar; validation on the VAL split every few minutes (ARI-FG / MSC-FG of view 0
against its ground-truth masks: evaluation only, never a training signal); checkpoints every few minutes
(last.pt with optimiser state for --resume, best.pt by validation ARI-FG, and model.pt = best weights only).
A preset with ``train.budget_minutes`` stops once the wall time of all its resumed chunks reaches it; with
``train.rescan_every_s`` the training split is re-read that often and new scenes join the cache.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dreamup3d_perception.checkpoint import read_checkpoint, save_checkpoint
from dreamup3d_perception.config import DreamUp3DConfig, check_compatible, get_preset
from dreamup3d_perception.data import (
    cache_path,
    extend_cache,
    load_or_build_cache,
    make_batch,
    save_cache,
    scene_files,
    valid_items,
    view_frame,
)
from dreamup3d_perception.model import DreamUp3D
from dreamup3d_perception.pipeline import DreamUp3DPipeline, PipelineConfig
from workcell.errors import CheckpointError, ConfigError, InputError
from workcell.metrics.segmentation import ari_fg, msc


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        default="cpu",
        help="preset name: cpu | gpu | test | clutter_cpu | clutter_gpu | clutter_test (default cpu)",
    )
    p.add_argument("--data", required=True, help="tabletop dataset directory (with train/ and val/)")
    p.add_argument("--out", required=True, help="output directory (checkpoints, log.jsonl, caches)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--max-minutes", type=float, default=None, help="stop after this wall time (checkpoint first)")
    p.add_argument("--max-iters", type=int, default=None, help="override the preset's iteration count")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: the preset's)")
    p.add_argument("--train-limit", type=int, default=None, help="use only the first N training scenes")
    p.add_argument("--workers", type=int, default=2, help="processes for the one-off preprocessing cache")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the preset's)")
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        help="start from the weights of this checkpoint (fine-tuning; its config must match the preset's network)",
    )
    p.add_argument("--lr", type=float, default=None, help="override the preset's learning rate")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a config field (repeatable), e.g. --set train.voxel_jitter=false --set object.voxels_infer=8",
    )


def apply_overrides(cfg: DreamUp3DConfig, items: list[str]) -> None:
    """``SECTION.KEY=VALUE`` strings -> typed overrides of cfg in place (the field's current type decides the parsing)."""
    for item in items:
        key, sep, val = item.partition("=")
        sec, dot, name = key.partition(".")
        part = getattr(cfg, sec, None) if dot else None
        if not sep or part is None or not dataclasses.is_dataclass(part) or not hasattr(part, name):
            raise ConfigError(
                f"--set {item!r}: expected SECTION.KEY=VALUE with a field of DreamUp3DConfig, e.g. train.lr=2e-4"
            )
        old = getattr(part, name)
        try:
            if isinstance(old, bool):
                if val.lower() not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                    raise ValueError(val)
                new: object = val.lower() in ("1", "true", "yes", "on")
            elif isinstance(old, tuple):
                new = tuple(type(old[0])(v) for v in val.split(",")) if old else tuple(val.split(","))
            else:
                new = type(old)(val)
        except ValueError as exc:
            raise ConfigError(f"--set {item!r}: {val!r} is not a {type(old).__name__}") from exc
        setattr(part, name, new)


def validate(model: DreamUp3D, root: str, n_scenes: int, seed: int = 0) -> dict[str, float]:
    """ARI-FG / MSC-FG of view 0 of the first n validation scenes, through the full pipeline."""

    was = model.training
    model.eval()
    pipe = DreamUp3DPipeline(model, "dreamup3d", PipelineConfig(seed=seed, threads=torch.get_num_threads()))
    aris, mscs, n_obj = [], [], []
    for f in scene_files(root, "val")[:n_scenes]:
        with np.load(f, allow_pickle=False) as z:
            scene = {k: z[k] for k in ("rgb", "depth", "K", "T_world_camera", "mask")}
        pipe.reset()
        try:
            est = pipe.process(view_frame(scene, 0))
        except InputError:
            continue
        gt = scene["mask"][0].astype(np.int64)
        a = ari_fg(gt, est.instance_mask.astype(np.int64))
        if not math.isnan(a):
            aris.append(a)
            mscs.append(msc(gt, est.instance_mask.astype(np.int64), foreground_only=True))
        n_obj.append(len(est.objects))
    model.train(was)
    return {
        "val_ari_fg": float(np.mean(aris)) if aris else float("nan"),
        "val_msc_fg": float(np.mean(mscs)) if mscs else float("nan"),
        "val_objects": float(np.mean(n_obj)) if n_obj else 0.0,
        "val_n": len(aris),
    }


def run(args: argparse.Namespace) -> int:
    cfg = get_preset(args.config)
    if args.max_iters:
        cfg.train.max_iters = args.max_iters
    if args.seed is not None:
        cfg.train.seed = args.seed
    if args.lr is not None:
        cfg.train.lr = args.lr
    apply_overrides(cfg, args.set)
    threads = args.threads or cfg.train.threads
    torch.set_num_threads(threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seed = cfg.train.seed
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)

    model = DreamUp3D(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.train.lr)
    it, best, elapsed_before = 0, -1.0, 0.0
    if args.resume and (out / "last.pt").exists():
        payload = read_checkpoint(out / "last.pt")
        saved = DreamUp3DConfig.from_dict(payload["config"])
        check_compatible(saved, cfg)
        model.load_state_dict(payload["state_dict"])
        ts = payload.get("train_state", {})
        if "optimizer" in ts:
            opt.load_state_dict(ts["optimizer"])
        it = int(ts.get("iteration", 0))
        best = float(ts.get("best", -1.0))
        elapsed_before = float(ts.get("elapsed_s", 0.0))
        rng = np.random.default_rng([seed, it])
        gen = torch.Generator().manual_seed(seed + it)
        print(f"resumed from {out / 'last.pt'} at iteration {it} (best val ARI-FG {best:.3f})")
    elif args.init is not None:  # fine-tuning: weights only; a fresh optimiser, iterations from 0
        payload = read_checkpoint(args.init)
        check_compatible(DreamUp3DConfig.from_dict(payload["config"]), cfg)
        model.load_state_dict(payload["state_dict"])
        print(f"initialised from {args.init}")
    elif args.resume:
        print(f"no {out / 'last.pt'}: starting from scratch")

    grow = cfg.train.rescan_every_s > 0
    cache = load_or_build_cache(args.data, "train", cfg, out, args.train_limit, args.workers, grow=grow)
    items = valid_items(cache)
    print(f"training on {len(cache)} scenes ({len(items)} usable views)")
    if not items:
        raise CheckpointError("no usable training views (every view empty after preprocessing)")

    def has_val() -> bool:  # the val split may still be being generated when training starts
        d = Path(args.data) / "val"
        return d.is_dir() and any(d.glob("scene_*.npz"))

    log = open(out / "log.jsonl", "a")
    t_start = time.monotonic()
    t_ckpt = t_val = t_scan = t_start
    limit_s = args.max_minutes * 60.0 if args.max_minutes else math.inf
    budget_s = cfg.train.budget_minutes * 60.0 if cfg.train.budget_minutes > 0 else math.inf
    if elapsed_before >= budget_s:
        print(
            f"the preset's budget of {cfg.train.budget_minutes:.0f} min is spent ({elapsed_before / 60:.1f} min trained)"
        )

    def checkpoint(kind: str, metrics: dict | None = None) -> None:
        ts = {
            "optimizer": opt.state_dict(),
            "iteration": it,
            "best": best,
            "elapsed_s": elapsed_before + time.monotonic() - t_start,
            "threads": threads,
        }
        save_checkpoint(out / "last.pt", model, {"train_state": ts})
        if kind == "best":
            save_checkpoint(
                out / "best" / "model.pt",
                model,
                {"train_info": {"iteration": it, "elapsed_s": ts["elapsed_s"], "threads": threads, **(metrics or {})}},
            )

    model.train()
    bar = tqdm(total=cfg.train.max_iters, initial=it, desc=f"train dreamup3d[{cfg.preset}]", dynamic_ncols=True)
    ema: dict[str, float] = {}
    while it < cfg.train.max_iters and elapsed_before < budget_s:
        sel = [items[i] for i in rng.choice(len(items), cfg.train.batch_size)]
        batch = make_batch(cache, sel, cfg, rng)
        losses = model(batch, gen)
        if not torch.isfinite(losses["loss"]):
            print(f"non-finite loss at iteration {it}: skipped", {k: float(v) for k, v in losses.items()})
            opt.zero_grad(set_to_none=True)
            it += 1
            continue
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.train.grad_clip)
        opt.step()
        it += 1
        for k, v in losses.items():
            ema[k] = 0.98 * ema.get(k, float(v)) + 0.02 * float(v)
        bar.update(1)
        if it % 10 == 0:
            bar.set_postfix(loss=f"{ema['loss']:.3f}", att=f"{ema['att']:.3f}", obj=f"{ema['n_valid']:.1f}")
        if it % 50 == 0:
            log.write(
                json.dumps(
                    {
                        "it": it,
                        "t": round(elapsed_before + time.monotonic() - t_start, 1),
                        **{k: round(v, 5) for k, v in ema.items()},
                    }
                )
                + "\n"
            )
            log.flush()
        now = time.monotonic()
        done = it >= cfg.train.max_iters or now - t_start > limit_s or elapsed_before + now - t_start >= budget_s
        if grow and not done and now - t_scan > cfg.train.rescan_every_s:
            added = extend_cache(cache, args.data, "train", cfg, args.train_limit, workers=1)
            if added:
                save_cache(cache, cache_path(cfg, "train", out, args.train_limit))
                items = valid_items(cache)
                tqdm.write(f"[data] +{added} scenes: {len(cache)} scenes, {len(items)} usable views")
                log.write(json.dumps({"it": it, "scenes": len(cache)}) + "\n")
            t_scan = time.monotonic()
        if (now - t_val > cfg.train.val_every_s or done) and has_val():
            metrics = validate(model, args.data, cfg.train.val_scenes, seed)
            t_val = time.monotonic()
            log.write(json.dumps({"it": it, "val": metrics}) + "\n")
            log.flush()
            tqdm.write(f"[val] it {it}: " + ", ".join(f"{k} {v:.3f}" for k, v in metrics.items()))
            if metrics["val_ari_fg"] > best:
                best = metrics["val_ari_fg"]
                checkpoint("best", metrics)
            t_ckpt = time.monotonic()
            checkpoint("last")
        elif now - t_ckpt > cfg.train.ckpt_every_s or done:
            checkpoint("last")
            t_ckpt = time.monotonic()
        if done:
            break
    bar.close()
    checkpoint("last")
    if best < 0:  # never validated: the last weights are the deliverable
        checkpoint("best")
    log.close()
    print(f"stopped at iteration {it}; best val ARI-FG {best:.3f}; checkpoints in {out}")
    os.sync()
    return 0
