"""Scoring APEX on videos with ground truth: segmentation (ARI, MSC), tracking (MOT), the robot arm.

Ground truth conventions (the `pushing` dataset labels the robot as background, 0):
- ARI-FG / MSC-FG: over the objects only (pixels with ground-truth label > 0), as the thesis, per frame. On a
  frame with one object ARI-FG is 1 when all its pixels share one label and 0 otherwise (the adjusted index of one
  ground-truth cluster), so it is also reported apart for frames with one object and with two or more.
- ARI / MSC (full image): the robot arm is its own ground-truth segment (label ROBOT_LABEL) beside
  the background, since APEX is meant to segment the arm (thesis fig. 4.3). The variant with the
  robot merged into the background is reported as ``ari_robot_as_bg``.
- MOT: ground-truth tracks are the objects and, in ``mot_with_robot``, also the arm (one track).
  ``mot`` (objects only) counts a predicted arm track as false positives. ``mot_arm_ignored`` (a breakdown,
  not a bar) scores the objects only after removing, frame by frame, the predicted segments that lie mostly
  (> 50 % of their pixels) on the arm, as MOT16 removes predictions matched to distractors before counting
  false positives.
- Robot segmented in a frame (where >= ROBOT_MIN_PIXELS robot pixels are visible): the predicted
  components that lie mostly (> 50% of their pixels) on the robot, taken together, have IoU > 0.5
  with the robot mask. ``robot_single`` is the stricter rate where one component alone has IoU > 0.5.
Predictions are upsampled (nearest) to the ground-truth resolution before scoring.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch

from apex_tracker.data import Video
from apex_tracker.model import Apex, model_device
from apex_tracker.readout import read_video_labels

ROBOT_LABEL = 65000
ROBOT_MIN_PIXELS = 20


def upsample_labels(lab: np.ndarray, size: int) -> np.ndarray:
    """(T, s, s) labels -> (T, size, size), nearest."""
    s = lab.shape[-1]
    if s == size:
        return lab
    idx = (np.arange(size) * s // size).astype(int)
    return lab[:, idx][:, :, idx]


@torch.no_grad()
def predict_video(model: Apex, rgb: np.ndarray, rgb_full: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """rgb (T, S, S, 3) uint8 at the model size -> (component labels, track-id labels), each (T, S, S); with
    ``rgb_full`` (T, H, W, 3), the video at its native size, and ``readout_size`` set, at readout_size instead."""
    dev = model_device(model)  # the model's device (training on an accelerator validates there)
    x = torch.from_numpy(rgb).permute(0, 3, 1, 2).float()[None].to(dev) / 255.0
    outs = model.infer(x)
    full = None if rgb_full is None else torch.from_numpy(np.ascontiguousarray(rgb_full)).permute(0, 3, 1, 2).float().to(dev) / 255.0
    comps, tracks = [], []
    for c, t in read_video_labels(outs, model.cfg, full):
        comps.append(c[0].cpu().numpy())
        tracks.append(t[0].cpu().numpy())
    return np.stack(comps), np.stack(tracks)


def robot_segmented(pred: np.ndarray, robot: np.ndarray) -> tuple[bool, bool]:
    """(union of mostly-on-robot components IoU > 0.5, one component IoU > 0.5) for one frame."""
    union = np.zeros_like(robot)
    single = False
    for lab in np.unique(pred):
        if lab == 0:
            continue
        m = pred == lab
        inter = np.logical_and(m, robot).sum()
        if inter / m.sum() > 0.5:
            union |= m
        if inter / np.logical_or(m, robot).sum() > 0.5:
            single = True
    iou = np.logical_and(union, robot).sum() / max(np.logical_or(union, robot).sum(), 1)
    return bool(iou > 0.5), single


def drop_arm_segments(pred: np.ndarray, robot: np.ndarray) -> np.ndarray:
    """(T, H, W) predicted labels with the segments lying mostly (> 50 % of their pixels) on the arm set to 0."""
    out = pred.copy()
    for t in range(pred.shape[0]):
        for lab in np.unique(pred[t]):
            if lab == 0:
                continue
            m = pred[t] == lab
            if np.logical_and(m, robot[t]).sum() > 0.5 * m.sum():
                out[t][m] = 0
    return out


def score_videos(
    model: Apex, videos: Iterable[Video], gt_full: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
) -> dict[str, float]:
    """Score videos. ``videos`` at the model size; ``gt_full`` optionally yields (mask, robot_mask, rgb) at the
    native resolution per video (then predictions are upsampled to it, and read at ``readout_size`` from that rgb
    when the model's config sets it), else the resized GT is used."""
    from workcell.metrics.segmentation import ari, ari_fg, msc
    from workcell.metrics.tracking import mot_scores

    model.eval()
    rows: list[dict[str, float]] = []
    mot_obj, mot_rob, mot_ign = [], [], []
    rob_union = rob_single = rob_frames = 0
    gt_iter = iter(gt_full) if gt_full is not None else None
    n_videos = 0
    for v in videos:
        if gt_iter is not None:
            mask, robot, rgb_full = next(gt_iter)
            _, tracks = predict_video(model, v.rgb, rgb_full)
        else:
            mask, robot = v.mask, v.robot_mask
            _, tracks = predict_video(model, v.rgb)
        tracks = upsample_labels(tracks, mask.shape[-1])
        mask = mask.astype(np.int64)
        with_robot = np.where(robot & (mask == 0), ROBOT_LABEL, mask)
        for t in range(mask.shape[0]):
            r = {
                "ari_fg": ari_fg(mask[t], tracks[t]),
                "msc_fg": msc(mask[t], tracks[t], foreground_only=True),
                "ari": ari(with_robot[t], tracks[t]),
                "msc": msc(with_robot[t], tracks[t]),
                "ari_robot_as_bg": ari(mask[t], tracks[t]),
            }
            n_obj = len(np.unique(mask[t][mask[t] > 0]))  # ARI-FG split by the objects visible
            r["ari_fg_one_object"] = r["ari_fg"] if n_obj == 1 else float("nan")
            r["ari_fg_two_plus"] = r["ari_fg"] if n_obj >= 2 else float("nan")
            rows.append(r)
            if robot[t].sum() >= ROBOT_MIN_PIXELS:
                u, s = robot_segmented(tracks[t], robot[t])
                rob_frames += 1
                rob_union += u
                rob_single += s
        mot_obj.append((mask, tracks))
        mot_rob.append((with_robot, tracks))
        mot_ign.append((mask, drop_arm_segments(tracks, robot)))
        n_videos += 1
    out: dict[str, float] = {"videos": float(n_videos), "frames": float(len(rows))}
    for k in rows[0] if rows else []:
        vals = np.array([r[k] for r in rows], float)
        vals = vals[np.isfinite(vals)]
        out[k] = float(vals.mean()) if len(vals) else float("nan")
        out[k + "_std"] = float(vals.std()) if len(vals) else float("nan")
    for name, data in (("mot", mot_obj), ("mot_with_robot", mot_rob), ("mot_arm_ignored", mot_ign)):
        if data:
            s = mot_scores(data)
            for k in ("mota", "motp", "matches", "id_switches", "false_positives", "misses", "mostly_detected", "mostly_tracked"):
                out[f"{name}_{k}"] = float(getattr(s, k))
            out[f"{name}_id_switches_per_video"] = s.num_switches / max(n_videos, 1)
    out["robot_frames"] = float(rob_frames)
    out["robot_segmented_rate"] = rob_union / rob_frames if rob_frames else float("nan")
    out["robot_single_component_rate"] = rob_single / rob_frames if rob_frames else float("nan")
    return out


def _native_gt(split_dir, names: list[str]):  # noqa: ANN001, ANN202
    for n in names:
        with np.load(split_dir / f"{n}.npz") as z:
            yield z["mask"], z["robot_mask"], z["rgb"]


MD_ROWS = [
    ("ari_fg", "ARI-FG", ">= 0.8", 0.89), ("ari_fg_one_object", "ARI-FG, frames with one object", "", None),
    ("ari_fg_two_plus", "ARI-FG, frames with two or more objects", "", None), ("msc_fg", "MSC-FG", ">= 0.65", 0.73), ("ari", "ARI (arm its own segment)", ">= 0.85", 0.93),
    ("msc", "MSC (arm its own segment)", "", 0.80), ("ari_robot_as_bg", "ARI (arm as background)", "", None),
    ("mot_mota", "MOTA (objects)", ">= 40", 50.5), ("mot_motp", "MOTP (objects)", "", 83.2), ("mot_matches", "Match %", "", 79.7),
    ("mot_id_switches_per_video", "ID switches per video", "<= 1", None), ("mot_false_positives", "FP %", "", 29.2),
    ("mot_misses", "Miss %", "", 20.0), ("mot_with_robot_mota", "MOTA (objects + arm as a track)", "", None),
    ("mot_arm_ignored_mota", "MOTA (objects; segments mostly on the arm ignored)", "", None),
    ("mot_arm_ignored_false_positives", "FP % (segments mostly on the arm ignored)", "", None),
    ("robot_segmented_rate", "arm segmented (of frames with the arm visible)", ">= 0.8", None),
    ("robot_single_component_rate", "arm as one component (IoU > 0.5)", "", None),
]


def _write_md(scores: dict, args, argv) -> None:  # noqa: ANN001
    """A Markdown table beside the JSON (same name, .md), with the project's bars and the thesis's APEX."""
    import sys

    md = [f"# APEX on pushing/{args.split} ({int(scores['videos'])} videos, {int(scores['frames'])} frames)", "",
          f"Command: `python -m apex_tracker.evaluate {' '.join(argv if argv is not None else sys.argv[1:])}`", "",
          "| metric | measured | bar | thesis APEX (Table 4.1/4.2) |", "|---|---|---|---|"]
    for k, label, bar, thesis in MD_ROWS:
        v = scores.get(k, float("nan"))
        md.append(f"| {label} | {v:.3f} | {bar} | {'' if thesis is None else thesis} |")
    md += ["", "Thesis: P2D, 128x128, 4e4 iterations on a GPU, mean of 4 seeds; MOT figures in %. "
           "Definitions in the docstring of apex_tracker/evaluate.py.", ""]
    args.out.with_suffix(".md").write_text("\n".join(md))


def main(argv: list[str] | None = None) -> int:
    """`python -m apex_tracker.evaluate`: APEX's own scores (incl. the robot-arm rate and MOT with the arm
    as a track) on a pushing split, ground truth at its native resolution; writes JSON (+ a PNG figure)."""
    import argparse
    import json
    from pathlib import Path

    from apex_tracker.checkpoint import INFERENCE_FIELDS, load_model, set_inference_options
    from apex_tracker.data import VideoFolder, load_video
    from apex_tracker.figures import video_figure

    p = argparse.ArgumentParser(prog="python -m apex_tracker.evaluate", description=main.__doc__)
    p.add_argument("--checkpoint", type=Path, required=True, help="model.pt")
    p.add_argument("--data", type=Path, required=True, help="pushing dataset directory")
    p.add_argument("--split", default="test", help="split (default: test)")
    p.add_argument("--limit", type=int, default=None, help="first N videos only")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--out", type=Path, required=True, help="JSON file to write")
    p.add_argument("--figure", type=Path, default=None, help="PNG of the first video (input, recon, tracks, GT)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"override an inference-time field of the checkpoint's config (repeatable): {', '.join(INFERENCE_FIELDS)}")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = load_model(args.checkpoint)
    set_inference_options(model, args.set)
    folder = VideoFolder(args.data / args.split, model.cfg.image_size, limit=args.limit)
    names = [v.name for v in folder.videos]
    from tqdm import tqdm

    scores = score_videos(model, tqdm(folder.videos, desc=f"apex {args.split}"), _native_gt(folder.dir, names))
    scores.update({"checkpoint": str(args.checkpoint), "data": str(args.data), "split": args.split, "options": list(args.set),
                   "first": names[0] if names else "", "last": names[-1] if names else ""})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(scores, indent=2) + "\n")
    _write_md(scores, args, argv)
    if args.figure is not None and folder.videos:
        native = load_video(folder.dir / f"{names[0]}.npz", None) if model.cfg.readout_size else None
        video_figure(model, folder.videos[0], args.figure, native=native)
    for k in ("ari_fg", "msc_fg", "ari", "msc", "mot_mota", "mot_id_switches_per_video", "mot_with_robot_mota", "mot_arm_ignored_mota",
              "robot_segmented_rate", "robot_single_component_rate"):
        print(f"{k:32s} {scores.get(k, float('nan')):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
