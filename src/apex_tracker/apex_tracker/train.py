"""Train APEX unsupervised on `pushing` videos (no labels are read for training; validation scores
ARI-FG/MSC-FG/ARI on the val split).

  workcell train apex --config cpu --data data/pushing --out runs/apex_cpu [--resume] [--max-minutes M]

Writes to --out: last.pt (model + optimiser + RNG, for --resume), best.pt (best validation score,
shipping format), log.jsonl (one line per log/validation step); with --keep-val-checkpoints also val_NNNNN.pt
(shipping format) at every validation, to choose among them afterwards with another read.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from apex_tracker.checkpoint import cpu_state_dict, save_model
from apex_tracker.config import ABLATIONS, PRESETS, ApexConfig, get_preset
from apex_tracker.data import Video, VideoFolder, sample_clips, synthetic_video
from apex_tracker.evaluate import score_videos
from apex_tracker.figures import video_figure
from apex_tracker.model import Apex
from workcell.errors import CheckpointError, ConfigError, DatasetError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="cpu", choices=sorted(PRESETS), help="named preset (default: cpu)")
    p.add_argument("--data", type=Path, help="pushing dataset directory (with train/ and val/)")
    p.add_argument("--train-videos", type=int, default=None, metavar="N",
                   help="read only the first N training videos (smoke runs; default: all)")
    p.add_argument("--synthetic", type=int, default=0, help="train on N synthetic moving-shape videos instead of --data")
    p.add_argument("--out", type=Path, required=True, help="run directory (checkpoints, log)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--init", type=Path, help="start from the weights of this checkpoint (fine-tuning)")
    p.add_argument("--reinit", action="append", default=[], metavar="MODULE",
                   help="with --init: re-initialise this submodule as a newly built model has it (repeatable), e.g. --reinit prop_where_head")
    p.add_argument("--max-minutes", type=float, default=None, help="stop (with a checkpoint) after this wall time")
    p.add_argument("--stop-at", type=int, default=None, metavar="N",
                   help="stop after iteration N (a final validation and a checkpoint, as --max-minutes does) without "
                        "changing the preset's iteration count, so the schedules stay those of the full run: repeats a "
                        "time-limited run on a machine of another speed")
    p.add_argument("--iterations", type=int, default=None, help="override the preset's iteration count")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: the preset's)")
    p.add_argument("--ablation", choices=ABLATIONS, default=None, help="thesis Table 4.3 ablation")
    p.add_argument("--seed", type=int, default=None, help="override the preset's seed")
    p.add_argument("--lr", type=float, default=None, help="override the preset's learning rate")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override any ApexConfig field (repeatable), e.g. --set max_scale=0.5"
    )
    p.add_argument("--keep-val-checkpoints", action="store_true",
                   help="also save the weights at every validation as OUT/val_NNNNN.pt (shipping format; the training "
                        "itself is unchanged)")
    p.add_argument("--device", default="cpu",
                   help="torch device to train on: cpu (default), cuda, cuda:N, or auto (cuda when one is there); "
                        "the weights in best.pt and last.pt are CPU tensors either way")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def resolve_device(name: str) -> torch.device:
    """``--device`` -> a torch device; a clear error where the asked-for accelerator is not there."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except RuntimeError as exc:
        raise ConfigError(f"--device {name!r}: not a torch device ({exc})") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {name!r}: this machine has no CUDA device (torch {torch.__version__})")
    if dev.type not in ("cpu", "cuda"):
        raise ConfigError(f"--device {name!r}: only cpu and cuda are supported")
    return dev


def _parse_set(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings -> typed ApexConfig overrides (the field's type decides the parsing)."""
    types = {f.name: type(getattr(ApexConfig(), f.name)) for f in fields(ApexConfig)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or key not in types:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE with KEY an ApexConfig field")
        t = types[key]
        if t is bool:
            out[key] = val.lower() in ("1", "true", "yes", "on")
        elif t is tuple:
            out[key] = tuple(int(v) for v in val.split(","))
        else:
            out[key] = t(val)
    return out


def _overrides(args: argparse.Namespace) -> dict:
    o = {}
    for k in ("iterations", "threads", "ablation", "seed", "lr"):
        if getattr(args, k) is not None:
            o[k] = getattr(args, k)
    o.update(_parse_set(getattr(args, "set", None) or []))
    return o


def _init_static_background(model: Apex, train_videos: list[Video]) -> None:
    """The static background: the per-pixel median of (up to 2000) training frames (no labels involved)."""
    frames = np.concatenate([v.rgb[:: max(1, v.rgb.shape[0] // 4)] for v in train_videos[:500]])[:2000]
    model.background.init_static(torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0)


def run(args: argparse.Namespace) -> int:
    cfg = get_preset(args.config, **_overrides(args))
    device = resolve_device(getattr(args, "device", "cpu"))
    torch.set_num_threads(cfg.threads)
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True  # fixed input sizes
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)

    # --- data -------------------------------------------------------------------------------
    train_folder: VideoFolder | None = None
    val_videos: list[Video]
    if args.synthetic:
        train_videos = [synthetic_video(s, cfg.image_size) for s in range(args.synthetic)]
        val_videos = [synthetic_video(10**6 + s, cfg.image_size) for s in range(cfg.val_videos)]
    elif args.data is not None:
        train_folder = VideoFolder(args.data / "train", cfg.image_size, limit=getattr(args, "train_videos", None))
        train_videos = train_folder.videos
        val_dir = args.data / "val"
        val_videos = VideoFolder(val_dir, cfg.image_size, limit=cfg.val_videos).videos if val_dir.is_dir() else []
    else:
        raise DatasetError("give --data DIR or --synthetic N")
    if not train_videos:
        raise DatasetError(f"{args.data}/train holds no videos yet")

    # --- model ------------------------------------------------------------------------------
    model = Apex(cfg)
    it, best, elapsed = 0, -float("inf"), 0.0
    resumed: dict | None = None  # the --resume checkpoint: its optimiser state is loaded once the model is on its device
    last = out / "last.pt"
    if args.resume and last.exists():
        ck = torch.load(last, map_location="cpu", weights_only=True)
        mismatch = sorted(k for k, v in cfg.to_dict().items() if k != "iterations" and ck["config"].get(k) != v)
        if mismatch:
            raise CheckpointError(f"{last}: trained with another config (differs in {mismatch}); resume with the same preset and overrides")
        model.load_state_dict(ck["state_dict"])
        resumed = ck
        it, best, elapsed = int(ck["iteration"]), float(ck["best"]), float(ck["elapsed"])
        torch.set_rng_state(ck["torch_rng"])
        rng = np.random.default_rng([cfg.seed, it])
        print(f"resumed from {last} at iteration {it}")
    elif args.init is not None:
        ck = torch.load(args.init, map_location="cpu", weights_only=True)
        state = dict(ck["state_dict"])
        new_heads = ("prop_where_head.", "prop_what_head.", "prior_prop_res.")  # modules a config switch adds (prop_residual)
        init_size = int(ck.get("config", {}).get("image_size", cfg.image_size))
        own = model.state_dict()
        misfit = {k for k, v in state.items() if k in own and own[k].shape != v.shape}
        state = {k: v for k, v in state.items() if k not in misfit}
        if init_size != cfg.image_size:
            # another resolution (e.g. a 128x128 fine-tune of 64x64 weights): every convolution and glimpse works
            # on normalised boxes and carries over; the static background image is re-set from the training frames
            # at the new size (as a fresh run does), and the layers that the background's encoder and decoder add
            # or drop with the image size (its decoder's upsampling stack ends at H/4) start as newly built
            state = {k: v for k, v in state.items() if not k.startswith("background.dec.")}
            misfit = {k for k in misfit if k != "background.static" and not k.startswith("background.dec.")}
            new_heads = (*new_heads, "background.static", "background.enc.", "background.dec.")
            print(f"initialising a {cfg.image_size}x{cfg.image_size} model from {init_size}x{init_size} weights")
        missing, unexpected = model.load_state_dict(state, strict=False)
        bad = sorted(misfit) + list(unexpected) + [k for k in missing if not k.startswith(new_heads)]
        if bad:
            raise CheckpointError(f"{args.init}: weights do not fit this config ({bad[:5]})")
        if init_size != cfg.image_size:
            _init_static_background(model, train_videos)
        fresh = dict(Apex(cfg).named_modules()) if args.reinit else {}
        for name in args.reinit:
            sub = dict(model.named_modules()).get(name)
            if sub is None or sub is model:
                raise ConfigError(f"--reinit {name!r}: no such submodule of Apex")
            # as a newly built model has it (the residual heads' zero init included)
            sub.load_state_dict(fresh[name].state_dict())
        print(f"initialised from {args.init}" + (f", re-initialised {', '.join(args.reinit)}" if args.reinit else ""))
    else:
        _init_static_background(model, train_videos)
    model.to(device)
    if device.type != "cpu":
        print(f"training on {device} ({torch.cuda.get_device_name(device)})")
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    if resumed is not None:
        opt.load_state_dict(resumed["optim"])  # Adam's moments follow the parameters' device
        if device.type == "cuda" and "cuda_rng" in resumed:
            torch.cuda.set_rng_state(resumed["cuda_rng"], device)

    def checkpoint() -> None:
        torch.save(
            {
                "config": cfg.to_dict(),
                "state_dict": cpu_state_dict(model),
                "optim": opt.state_dict(),
                "iteration": it,
                "best": best,
                "elapsed": elapsed + time.time() - t_start,
                "torch_rng": torch.get_rng_state(),
                **({"cuda_rng": torch.cuda.get_rng_state(device)} if device.type == "cuda" else {}),
            },
            out / "last.pt.tmp",
        )
        (out / "last.pt.tmp").replace(last)

    def validate() -> dict[str, float]:
        nonlocal best
        if not val_videos and args.data is not None and (args.data / "val").is_dir():
            val_videos.extend(VideoFolder(args.data / "val", cfg.image_size, limit=cfg.val_videos).videos)
        if not val_videos:
            return {}
        s = score_videos(model, val_videos)
        video_figure(model, val_videos[0], out / "val.png")
        model.train()
        score = float(np.nanmean([s["ari_fg"], s["msc_fg"], s["ari"]]))
        s["score"] = score
        info = {"iteration": it, "val": {k: float(v) for k, v in s.items()}}
        if score > best:
            best = score
            save_model(model, out / "best.pt", extra=info)
        if getattr(args, "keep_val_checkpoints", False):
            save_model(model, out / f"val_{it:05d}.pt", extra=info)
        return s

    log = (out / "log.jsonl").open("a")
    t_start = time.time()
    t_ckpt = time.time()
    model.train()
    bar = tqdm(total=cfg.iterations, initial=it, disable=args.quiet, desc="apex", dynamic_ncols=True)
    ema: dict[str, float] = {}
    while it < cfg.iterations:
        if args.max_minutes is not None and time.time() - t_start > 60 * args.max_minutes:
            print(f"stopping at --max-minutes {args.max_minutes}")
            break
        if args.stop_at is not None and it >= args.stop_at:
            print(f"stopping at --stop-at {args.stop_at}")
            break
        if train_folder is not None and it % 200 == 0 and not train_folder.complete:
            n = train_folder.rescan()
            if n:
                print(f"rescan: {n} new training videos ({len(train_folder)} in all)")
        tau = cfg.tau_start + (cfg.tau_end - cfg.tau_start) * min(1.0, it / max(cfg.tau_anneal, 1))
        x = sample_clips(train_videos, cfg.batch_size, cfg.seq_len, rng).to(device, non_blocking=True)
        terms = model(x, tau=tau)
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
        it += 1
        for k, v in terms.items():
            v = float(v.detach())
            ema[k] = 0.95 * ema.get(k, v) + 0.05 * v
        bar.update(1)
        bar.set_postfix(loss=f"{ema['loss']:.3f}", kl=f"{ema['kl']:.4f}", obj=f"{ema['objects']:.1f}")
        if it % 50 == 0:
            log.write(json.dumps({"it": it, "t": elapsed + time.time() - t_start, "tau": tau, **ema}) + "\n")
            log.flush()
        if it % cfg.val_every == 0 or it == cfg.iterations:
            s = validate()
            log.write(json.dumps({"it": it, "val": s}) + "\n")
            log.flush()
            if s:
                tqdm.write(f"[val {it}] ARI-FG {s['ari_fg']:.3f} MSC-FG {s['msc_fg']:.3f} ARI {s['ari']:.3f} MOTA {s['mot_mota']:.1f} robot {s['robot_segmented_rate']:.2f}")
        if time.time() - t_ckpt > 60 * cfg.ckpt_minutes:
            checkpoint()
            t_ckpt = time.time()
    bar.close()
    if it % cfg.val_every:
        s = validate()
        log.write(json.dumps({"it": it, "val": s}) + "\n")
    checkpoint()
    if not (out / "best.pt").exists():
        save_model(model, out / "best.pt", extra={"iteration": it})
    log.close()
    print(f"done: {it} iterations, best validation score {best:.3f}; checkpoints in {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m apex_tracker.train``: the same as ``workcell train apex``, without the workcell command's imports
    (what an accelerator machine with only torch, numpy and the metrics' packages needs)."""
    p = argparse.ArgumentParser(prog="python -m apex_tracker.train", description="train the APEX tracker")
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
