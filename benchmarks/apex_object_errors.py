"""Where APEX's labels go wrong on the objects: per ground-truth object instance, on the VALIDATION split.

    .venv/bin/python benchmarks/apex_object_errors.py [--checkpoint models/apex_cpu/model.pt] [--data data/pushing]
        [--split val] [--limit N] [--set KEY=VALUE ...] [--out benchmarks/results/apex_object_errors_val]

For every object visible in a frame (ground truth at the native resolution, the published labels upsampled to it
as in `python -m apex_tracker.evaluate`): its size (pixels, and the larger side of its bounding box), the share of its pixels labelled background, the share held by
its main label (the predicted label with most of its pixels), how many labels it is split into, whether its main
label is matched (IoU > 0.5, a rough stand-in for the MOT match), and for the main and the second label what
share of their own pixels lies on the robot arm. Rows by object size, plus the missed objects and the objects
with a second label. A second table takes the frames with one object, where ARI-FG is 1 only if every object pixel
has one label: how many are, and in the others how many object pixels lie outside the main label, how many of those
are background and how many lie inside the object (not on its one-pixel border). Diagnostic only: nothing is
chosen with it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SIZES = [(0, 100), (100, 200), (200, 400), (400, 800), (800, 1 << 20)]


def instance_rows(mask: np.ndarray, robot: np.ndarray, pred: np.ndarray) -> list[dict[str, float]]:
    """(H, W) ground truth, robot mask and predicted labels of one frame -> one dict per visible object."""
    rows = []
    for o in np.unique(mask[mask > 0]):
        mo = mask == o
        px = int(mo.sum())
        ys, xs = np.nonzero(mo)
        side = int(max(ys.max() - ys.min(), xs.max() - xs.min())) + 1
        labs, cnt = np.unique(pred[mo], return_counts=True)
        fg = sorted(((int(c), int(la)) for la, c in zip(labs, cnt) if la > 0), reverse=True)
        r = {"pixels": px, "side": side, "bg_share": float(cnt[labs == 0].sum()) / px, "labels": len(fg),
             "main_share": fg[0][0] / px if fg else 0.0, "matched": 0.0, "main_on_arm": 0.0,
             "second_share": fg[1][0] / px if len(fg) > 1 else 0.0, "second_on_arm": float("nan")}
        if fg:
            m = pred == fg[0][1]
            r["matched"] = float((m & mo).sum() / (m | mo).sum() > 0.5)
            r["main_on_arm"] = float((m & robot).sum() / m.sum())
        if len(fg) > 1:
            m = pred == fg[1][1]
            r["second_on_arm"] = float((m & robot).sum() / m.sum())
        rows.append(r)
    return rows


def one_object_row(mask: np.ndarray, pred: np.ndarray) -> dict[str, float] | None:
    """(H, W) ground truth and predicted labels of a frame with exactly one object -> its off-label pixel counts."""
    from scipy import ndimage

    objs = np.unique(mask[mask > 0])
    if len(objs) != 1:
        return None
    mo = mask == objs[0]
    labs, cnt = np.unique(pred[mo], return_counts=True)
    off = mo & (pred != labs[cnt.argmax()])
    return {"pixels": float(mo.sum()), "off": float(off.sum()), "off_bg": float((off & (pred == 0)).sum()),
            "off_inside": float((off & ndimage.binary_erosion(mo)).sum())}


def summarise_one_object(rows: list[dict[str, float]]) -> dict[str, float]:
    bad = [r for r in rows if r["off"] > 0]
    out = {"frames": float(len(rows)), "one_label": 1.0 - len(bad) / len(rows) if rows else float("nan")}
    if bad:
        off = np.array([r["off"] for r in bad])
        out.update({"off_median": float(np.median(off)), "off_share_median": float(np.median(off / np.array([r["pixels"] for r in bad]))),
                    "off_at_most_3": float(np.mean(off <= 3)), "off_bg_share": float(sum(r["off_bg"] for r in bad) / off.sum()),
                    "off_inside_share": float(sum(r["off_inside"] for r in bad) / off.sum())})
    return out


def summarise(rows: list[dict[str, float]]) -> dict[str, float]:
    keys = ("side", "bg_share", "main_share", "labels", "matched", "main_on_arm", "second_share")
    out = {"instances": float(len(rows))}
    for k in keys:
        out[k] = float(np.mean([r[k] for r in rows])) if rows else float("nan")
    sec = [r["second_on_arm"] for r in rows if r["labels"] > 1]
    out["with_second_label"] = len(sec) / len(rows) if rows else float("nan")
    out["second_on_arm_median"] = float(np.median(sec)) if sec else float("nan")
    out["main_mostly_arm"] = float(np.mean([r["main_on_arm"] > 0.3 for r in rows])) if rows else float("nan")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, default=REPO / "models" / "apex_cpu" / "model.pt")
    p.add_argument("--data", type=Path, default=REPO / "data" / "pushing")
    p.add_argument("--split", default="val")
    p.add_argument("--limit", type=int, default=None, help="first N videos only")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="inference options (apex_tracker.checkpoint)")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "apex_object_errors_val")
    args = p.parse_args(argv)
    import torch
    from tqdm import tqdm

    from apex_tracker.checkpoint import INFERENCE_FIELDS, load_model, set_inference_options
    from apex_tracker.data import VideoFolder
    from apex_tracker.evaluate import _native_gt, predict_video, upsample_labels

    torch.set_num_threads(1)
    model = load_model(args.checkpoint)
    set_inference_options(model, args.set)
    folder = VideoFolder(args.data / args.split, model.cfg.image_size, limit=args.limit)
    rows: list[dict[str, float]] = []
    one: list[dict[str, float]] = []
    for v, (mask, robot, rgb) in tqdm(zip(folder.videos, _native_gt(folder.dir, [v.name for v in folder.videos])),
                                      total=len(folder.videos), desc="videos"):
        _, tracks = predict_video(model, v.rgb, rgb)
        tracks = upsample_labels(tracks, mask.shape[-1])
        for t in range(mask.shape[0]):
            rows += instance_rows(mask[t].astype(np.int64), robot[t].astype(bool), tracks[t])
            r1 = one_object_row(mask[t].astype(np.int64), tracks[t])
            if r1 is not None:
                one.append(r1)
    groups = {f"{lo}-{hi if hi < 1 << 20 else 'max'} px": [r for r in rows if lo <= r["pixels"] < hi] for lo, hi in SIZES}
    groups = {"all": rows, **groups, "missed (main label IoU <= 0.5)": [r for r in rows if not r["matched"]]}
    res = {k: summarise(v) for k, v in groups.items() if v}
    res1 = summarise_one_object(one)
    cmd = "python benchmarks/apex_object_errors.py " + " ".join(argv if argv is not None else sys.argv[1:])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    opts = {k: getattr(model.cfg, k) for k in INFERENCE_FIELDS}
    args.out.with_suffix(".json").write_text(json.dumps({"command": cmd.strip(), "options": opts, "groups": res, "one_object_frames": res1}, indent=1) + "\n")
    cols = [("instances", "instances", "{:.0f}"), ("side", "larger side (pixels, mean)", "{:.1f}"), ("matched", "main label IoU > 0.5", "{:.2f}"), ("bg_share", "share labelled background", "{:.2f}"),
            ("main_share", "share of the main label", "{:.2f}"), ("labels", "labels per object", "{:.2f}"),
            ("with_second_label", "with a second label", "{:.2f}"), ("second_share", "share of the second label", "{:.2f}"),
            ("second_on_arm_median", "second label's pixels on the arm (median)", "{:.2f}"),
            ("main_mostly_arm", "main label > 30 % on the arm", "{:.2f}")]
    lines = [f"# APEX's labels on the {args.split} objects, per ground-truth instance", "",
             f"Command: `{cmd.strip()}`; options {json.dumps(opts)}. Definitions: the script's docstring.", "",
             "| objects (pixels at 128x128) | " + " | ".join(c for _, c, _ in cols) + " |", "|---|" + "---|" * len(cols)]
    for k, r in res.items():
        lines.append(f"| {k} | " + " | ".join(f.format(r[c]) for c, _, f in cols) + " |")
    if "off_median" in res1:
        lines += ["", "Frames with one object (ARI-FG is 1 there only when every object pixel has one label):", "",
                  "| frames | with one label | others: object pixels outside the main label (median) | as a share of the object (median) "
                  "| with at most 3 such pixels | of those pixels: background | inside the object (not on its border) |", "|---|---|---|---|---|---|---|",
                  f"| {res1['frames']:.0f} | {res1['one_label']:.3f} | {res1['off_median']:.0f} | {res1['off_share_median']:.2f} | "
                  f"{res1['off_at_most_3']:.2f} | {res1['off_bg_share']:.2f} | {res1['off_inside_share']:.2f} |"]
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
