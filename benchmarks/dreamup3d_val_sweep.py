"""DreamUp3D inference settings on the VALIDATION split: box IoU accuracy, rotation and centre errors.

    .venv/bin/python benchmarks/dreamup3d_val_sweep.py [--data data/tabletop] [--split val] [--scenes 200]
        [--settings default,one_seed,observed | all] [--out benchmarks/results/dreamup3d_val_sweep]

Each setting is a dict of pipeline options (`make_pipeline("dreamup3d" | "obpose", **options)`), run
over the first N scenes of the split, view 0, with the matching of `workcell evaluate` (Hungarian on
symmetry-aware box IoU, objects with >= 20 visible pixels). Per setting it writes acc@0.3/0.5/0.7,
mean IoU, the median ratio of predicted to true sorted box sides, the rotation error of the objects
without rotational symmetry (median / mean / p90) and the centre error along the camera's horizontal
viewing direction (median; negative = too close to the camera). This is how the shipped inference
options were chosen (docs/dreamup3d.md); it never reads the test split unless told to.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

# the settings of the session-3 sweep (docs/dreamup3d.md); "default" is the shipped checkpoint's
SETTINGS: dict[str, dict] = {
    "default": {},
    "one_seed_4cm": {"completion_seeds": 1, "completion_max_dist_m": 0.04},
    "no_box_on_table_one_seed": {"completion_seeds": 1, "completion_max_dist_m": 0.04, "box_on_table": False},
    "obpose": {"mode": "obpose"},
    **{f"one_seed_{int(d * 100)}cm": {"completion_seeds": 1, "completion_max_dist_m": d} for d in (0.02, 0.05, 0.06, 0.07, 0.08)},
    "one_seed_keep_all": {"completion_seeds": 1, "completion_max_dist_m": 0.0},
    "one_seed_occ0.3": {"completion_seeds": 1, "completion_max_dist_m": 0.04, "occupancy_threshold": 0.3},
    "one_seed_occ0.7": {"completion_seeds": 1, "completion_max_dist_m": 0.04, "occupancy_threshold": 0.7},
    "one_seed_occ0.4_6cm": {"completion_seeds": 1, "completion_max_dist_m": 0.06, "occupancy_threshold": 0.4},
    "one_seed_beta0": {"completion_seeds": 1, "completion_max_dist_m": 0.04, "box_beta": 0.0},
    "one_seed_beta0.05": {"completion_seeds": 1, "completion_max_dist_m": 0.04, "box_beta": 0.05},
    "two_seeds_4cm": {"completion_seeds": 2, "completion_max_dist_m": 0.04},
    "two_seeds_6cm": {"completion_seeds": 2, "completion_max_dist_m": 0.06},
    "three_seeds_5cm": {"completion_seeds": 3, "completion_max_dist_m": 0.05},
    "observed": {"box_rotation_from": "observed"},
    # session 5: a finer completion grid at inference (voxels_infer; the training grid stays 8^3) for the
    # checkpoint fine-tuned with train.voxel_jitter (the shipped one since session 5), two completion seeds;
    # vox12 / vox16 alone are the first look, on the session-2 weights
    **{f"vox{v}": {"voxels_infer": v} for v in (12, 16)},
    **{f"vox{v}_{int(d * 100)}cm": {"voxels_infer": v, "completion_max_dist_m": d, "completion_seeds": 2, "occupancy_threshold": 0.5}
       for v in (8, 12, 16) for d in (0.03, 0.04, 0.05)},
    **{f"vox{v}_{int(d * 100)}cm_occ{t}": {"voxels_infer": v, "completion_max_dist_m": d, "completion_seeds": 2, "occupancy_threshold": t}
       for v in (12, 16) for d in (0.03, 0.05) for t in (0.7, 0.8, 0.9)},
}
SESSION5 = [f"vox{v}_{c}cm" for v in (8, 12, 16) for c in (3, 4, 5)] + [
    f"vox{v}_{c}cm_occ{t}" for v in (12, 16) for c in (3, 5) for t in (0.7, 0.8)] + ["vox12_3cm_occ0.9", "vox12_5cm_occ0.9"]
SHORT = ["default", "one_seed_4cm", "observed", "obpose"]


def score(data: str, split: str, scenes: int, options: dict, checkpoint: str | None = None) -> dict:
    from workcell.datasets.loader import frame_from_sample, load_split, objects_from_sample
    from workcell.metrics.boxes import Box3D, match_boxes
    from workcell.pipelines import make_pipeline

    opts = dict(options)
    mode = opts.pop("mode", "dreamup3d")
    if checkpoint:
        opts["checkpoint"] = checkpoint
    pipe = make_pipeline(mode, **opts)
    ious, ratios, rot, along = [], [], [], []
    t0 = time.perf_counter()
    for s in load_split(data, split, limit=scenes):
        frame = frame_from_sample(s, 0)
        gm = s["mask"][0]
        pipe.reset()
        est = pipe.process(frame)
        vis = [o for o in objects_from_sample(s) if int((gm == o.mask_id).sum()) >= 20]
        pred = [o for o in est.objects if o.pose is not None and o.size is not None]
        matches = match_boxes([Box3D.from_pose(o.pose, o.size) for o in vis],
                              [Box3D.from_pose(o.pose, np.asarray(o.size, float)) for o in pred],
                              [o.symmetry for o in vis])
        cam = frame.T_world_camera[:3, 3]
        for m in matches:
            ious.append(m.iou)
            if m.pred_index is None:
                continue
            g, p = vis[m.gt_index], pred[m.pred_index]
            ratios.append(np.sort(np.asarray(p.size, float)) / np.sort(np.asarray(g.size, float)))
            if g.symmetry == "none":
                rot.append(np.degrees(m.rotation_error_rad))
            d = np.asarray(g.pose.position, float) - cam
            d[2] = 0.0
            along.append(float((np.asarray(p.pose.position, float) - g.pose.position) @ (d / np.linalg.norm(d))))
    iou = np.asarray(ious)
    return {
        "options": options, "scenes": scenes, "objects": int(iou.size),
        "acc@0.3": float((iou >= 0.3).mean()), "acc@0.5": float((iou >= 0.5).mean()), "acc@0.7": float((iou >= 0.7).mean()),
        "mean_iou": float(iou.mean()),
        "size_ratio_median_sorted": np.median(np.asarray(ratios), 0).round(3).tolist(),
        "rotation_error_deg_no_symmetry": {"median": float(np.median(rot)), "mean": float(np.mean(rot)),
                                           "p90": float(np.percentile(rot, 90)), "n": len(rot)},
        "centre_error_along_view_m_median": float(np.median(along)),
        "seconds": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=str(REPO / "data" / "tabletop"))
    p.add_argument("--split", default="val", help="val (default); choosing settings on test is not clean practice")
    p.add_argument("--scenes", type=int, default=200)
    p.add_argument("--settings", default=",".join(SHORT), help=f"comma-separated names, 'all', or 'session5' (the voxels_infer grid): {', '.join(SETTINGS)}")
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "dreamup3d_val_sweep"))
    p.add_argument("--checkpoint", default=None, help="model.pt to sweep (default: the shipped models/dreamup3d_cpu)")
    args = p.parse_args(argv)
    import torch
    from tqdm import tqdm

    torch.set_num_threads(1)
    names = (list(SETTINGS) if args.settings == "all" else SESSION5 if args.settings == "session5"
             else [n.strip() for n in args.settings.split(",") if n.strip()])
    unknown = [n for n in names if n not in SETTINGS]
    if unknown:
        print(f"error: unknown settings {unknown}; known: {', '.join(SETTINGS)}", file=sys.stderr)
        return 2
    rows = {n: score(args.data, args.split, args.scenes, SETTINGS[n], args.checkpoint) for n in tqdm(names, desc="settings", unit="setting")}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = "python benchmarks/dreamup3d_val_sweep.py " + " ".join(argv if argv is not None else sys.argv[1:])
    out.with_suffix(".json").write_text(json.dumps({"command": cmd, "split": args.split, "rows": rows}, indent=1))
    lines = [f"# DreamUp3D inference settings on the {args.split} split ({args.scenes} scenes, view 0)", "",
             f"Command: `{cmd.strip()}`", "",
             "| setting | options | acc@0.3 / 0.5 / 0.7 | sorted size ratio (median) | rotation error, no symmetry: median / mean (deg) | centre along view (m, median) |",
             "|---|---|---|---|---|---|"]
    for n, r in rows.items():
        rt = r["rotation_error_deg_no_symmetry"]
        lines.append(f"| {n} | `{json.dumps(r['options'])}` | {r['acc@0.3']:.3f} / {r['acc@0.5']:.3f} / {r['acc@0.7']:.3f} | "
                     f"{r['size_ratio_median_sorted']} | {rt['median']:.1f} / {rt['mean']:.1f} | {r['centre_error_along_view_m_median']:+.4f} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
