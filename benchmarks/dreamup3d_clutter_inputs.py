"""What DreamUp3D's preprocessing hands the network, scored against the ground truth (evaluation only).

    python benchmarks/dreamup3d_clutter_inputs.py --data data/clutter --split val --scenes 20

For each setting (pixel stride of a 640x480 frame, foreground height above the RANSAC table, the robot-base
cut) over view 0 of the first scenes of a split: the share of each object's pixels that become foreground
candidates (recall; flat objects are the ones at the edge), the input points per object and the share of
objects left with fewer than ``min_points`` of the N inputs (an object the model cannot keep), the share of
inputs that lie on no object (table or robot) and on the robot, and the preprocessing time. The masks are read
here only, to score; the preprocessing never sees them.

A second table asks what the IC-SBP embedding can tell apart before any training: for every pair of objects
in contact (the files' ``contacts``), a seed at the input point nearest one object's centroid and the kernel
alpha = exp(-|c - c_seed|^2 / sigma_0) (sigma_0 = 1 / (K ln 2), the start value) over both objects' inputs,
with c = position / 0.25 m alone and with the input colour added at the clutter preset's gate; the mean alpha
on the seed's own object (kept) and on the touching one (leaked).

A third asks how much of the table's texture a background colour plane of R x R cells over the workspace can
hold: the RMS colour residual of the table points after the mean colour of their cell (R = 1: one colour), and
the share of objects that rest on other objects only (the files' ``on_table``), which the footprint rule must
not pull down to the table. Writes benchmarks/results/dreamup3d_clutter_inputs_<data>.{md,json}.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dreamup3d_perception.config import get_preset
from dreamup3d_perception.data import scene_files, view_frame
from dreamup3d_perception.preprocess import in_workspace, prepare_input

RESULTS = Path(__file__).resolve().parent / "results"


def score(scenes: list[dict], pcfg, min_points: int) -> dict[str, float]:
    recall, per_obj, lost, off, robot, secs = [], [], [], [], [], []
    for sc in scenes:
        fr = view_frame(sc, 0)
        mask = sc["mask"][0].reshape(-1)
        rmask = sc["robot_mask"][0].reshape(-1) if "robot_mask" in sc else np.zeros_like(mask, bool)
        t0 = time.perf_counter()
        mi = prepare_input(fr, pcfg, np.random.default_rng(0))
        secs.append(time.perf_counter() - t0)
        if mi.n_fg == 0:
            continue
        lab = mask[mi.point_index]
        off.append(float((lab == 0).mean()))
        robot.append(float(rmask[mi.point_index].mean()))
        grid_lab = mask[mi.pixel_index]
        cand = in_workspace(mi.pixel_points, pcfg) & (mi.pixel_points[:, 2] > pcfg.fg_height_m)
        for o in np.unique(grid_lab[grid_lab > 0]):
            on = grid_lab == o
            if on.sum() < 5:
                continue
            recall.append(float(cand[on].mean()))
            n = int((lab == o).sum())
            per_obj.append(n)
            lost.append(n < min_points)
    return {
        "fg_recall": float(np.mean(recall)),
        "fg_recall_p10": float(np.percentile(recall, 10)),
        "points_per_object_median": float(np.median(per_obj)),
        "objects_lost": float(np.mean(lost)),
        "inputs_off_objects": float(np.mean(off)),
        "inputs_on_robot": float(np.mean(robot)),
        "objects": len(per_obj),
        "preprocess_s_median": float(np.median(secs)),
    }


def contact_leak(scenes: list[dict], pcfg, n_slots: int, rgb_gate: float, scale: float) -> dict[str, float]:
    sigma = 1.0 / (n_slots * np.log(2.0))
    out: dict[str, list[float]] = {"keep_pos": [], "leak_pos": [], "keep_rgb": [], "leak_rgb": []}
    for sc in scenes:
        if "contacts" not in sc:
            continue
        mi = prepare_input(view_frame(sc, 0), pcfg, np.random.default_rng(0))
        if mi.n_fg == 0:
            continue
        lab = sc["mask"][0].reshape(-1)[mi.point_index]
        ids = list(sc["mask_ids"])
        for i, j in zip(*np.nonzero(np.triu(sc["contacts"], 1))):
            a, b = lab == ids[i], lab == ids[j]
            if a.sum() < 10 or b.sum() < 10:
                continue
            pa = mi.points[a]
            seed = np.flatnonzero(a)[np.argmin(np.linalg.norm(pa - pa.mean(0), axis=1))]
            with_rgb = np.concatenate([mi.points / scale, rgb_gate * mi.colors], 1)
            for key, c in (("pos", mi.points / scale), ("rgb", with_rgb)):
                alpha = np.exp(-((c - c[seed]) ** 2).sum(1) / sigma)
                out[f"keep_{key}"].append(float(alpha[a].mean()))
                out[f"leak_{key}"].append(float(alpha[b].mean()))
    return {k: float(np.mean(v)) if v else float("nan") for k, v in out.items()} | {"pairs": len(out["keep_pos"])}


def table_texture(scenes: list[dict], pcfg, resolutions: tuple[int, ...]) -> dict[str, float]:
    out: dict[str, list[float]] = {str(r): [] for r in resolutions}
    ext = max(abs(v) for v in pcfg.workspace_max[:2] + pcfg.workspace_min[:2])
    for sc in scenes:
        mi = prepare_input(view_frame(sc, 0), pcfg, np.random.default_rng(0))
        pt, idx = mi.pixel_points, mi.pixel_index
        table = in_workspace(pt, pcfg) & (np.abs(pt[:, 2]) <= pcfg.plane_threshold_m)
        table &= sc["mask"][0].reshape(-1)[idx] == 0
        xy, rgb = pt[table, :2], sc["rgb"][0].reshape(-1, 3)[idx[table]].astype(np.float64) / 255.0
        for r in resolutions:
            cell = np.clip(((xy / ext + 1.0) / 2.0 * r).astype(int), 0, r - 1)
            key = cell[:, 0] * r + cell[:, 1]
            mean = np.zeros((r * r, 3))
            np.add.at(mean, key, rgb)
            mean /= np.maximum(np.bincount(key, minlength=r * r), 1)[:, None]
            out[str(r)].append(float(np.sqrt(((rgb - mean[key]) ** 2).sum(1).mean())))
    on_table = np.concatenate([sc["on_table"] for sc in scenes if "on_table" in sc]) if scenes else np.zeros(0)
    return {f"rms_{k}": float(np.mean(v)) for k, v in out.items()} | {
        "objects_on_objects_only": float((~on_table.astype(bool)).mean()) if len(on_table) else float("nan")
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default="data/clutter")
    p.add_argument("--split", default="val")
    p.add_argument("--scenes", type=int, default=20)
    p.add_argument("--preset", default="clutter_cpu", help="the preprocessing that the settings vary")
    p.add_argument("--strides", default="1,2,3,4")
    p.add_argument("--heights", default="0.008,0.005,0.004")
    p.add_argument("--out", default=str(RESULTS))
    args = p.parse_args(argv)
    cfg = get_preset(args.preset)
    keys = ("rgb", "depth", "K", "T_world_camera", "mask", "robot_mask", "contacts", "mask_ids", "on_table")
    scenes = []
    for f in scene_files(args.data, args.split)[: args.scenes]:
        with np.load(f, allow_pickle=False) as z:
            scenes.append({k: z[k] for k in keys if k in z.files})
    H, W = scenes[0]["depth"].shape[1:]
    rows = []
    settings = [(int(s), float(h), True) for s in args.strides.split(",") for h in args.heights.split(",")]
    settings += [(cfg.preprocess.pixel_stride, cfg.preprocess.fg_height_m, False)]
    for stride, h, cut in tqdm(settings, desc="settings"):
        pc = dataclasses.replace(
            cfg.preprocess,
            pixel_stride=stride,
            fg_height_m=h,
            robot_base_xyz=cfg.preprocess.robot_base_xyz if cut else (),
        )
        rows.append(
            {
                "stride": stride,
                "fg_height_m": h,
                "robot_base_cut": cut,
                **score(scenes, pc, cfg.segmentation.min_points),
            }
        )
    sg = cfg.segmentation
    leak = contact_leak(scenes, cfg.preprocess, sg.n_slots, sg.rgb_gate_init, sg.position_scale_m)
    res = (1, 16, 32, 64)
    tex = table_texture(scenes, cfg.preprocess, res)
    name = f"dreamup3d_clutter_inputs_{Path(args.data).name}"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(
        json.dumps(
            {
                "data": f"{args.data}/{args.split}",
                "scenes": len(scenes),
                "preset": args.preset,
                "n_points": cfg.preprocess.n_points,
                "rows": rows,
                "contact_alpha": leak,
                "table_texture": tex,
            },
            indent=2,
        )
        + "\n"
    )
    md = [
        f"# DreamUp3D inputs on {args.data}/{args.split} ({len(scenes)} scenes, view 0, {W}x{H}; preset "
        f"{args.preset}, N = {cfg.preprocess.n_points})",
        "",
        "| pixel stride | fg height | base cut | fg recall (mean / p10) | inputs per object (median) | objects < "
        f"{cfg.segmentation.min_points} inputs | inputs off objects | inputs on robot | preprocess s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        md.append(
            f"| {r['stride']} ({W // r['stride']}x{H // r['stride']}) | {r['fg_height_m'] * 1000:.0f} mm | "
            f"{'yes' if r['robot_base_cut'] else 'no'} | {r['fg_recall']:.3f} / {r['fg_recall_p10']:.3f} | "
            f"{r['points_per_object_median']:.0f} | {r['objects_lost']:.3f} | {r['inputs_off_objects']:.3f} | "
            f"{r['inputs_on_robot']:.4f} | {r['preprocess_s_median']:.3f} |"
        )
    md += [
        "",
        f"Objects in contact ({leak['pairs']} pairs), the kernel of a seed on one of them at the start of training "
        f"(K = {sg.n_slots}):",
        "",
        "| embedding | alpha on its object | alpha on the touching object |",
        "|---|---|---|",
        f"| position / {sg.position_scale_m} m | {leak['keep_pos']:.3f} | {leak['leak_pos']:.3f} |",
        f"| position + {sg.rgb_gate_init} x input colour | {leak['keep_rgb']:.3f} | {leak['leak_rgb']:.3f} |",
    ]
    md += [
        "",
        "Table colour (rgb in [0, 1]) left after a plane of R x R cells over the workspace:",
        "",
        "| R | " + " | ".join(str(r) for r in res) + " |",
        "|---|" + "---|" * len(res),
        "| RMS residual | " + " | ".join(f"{tex[f'rms_{r}']:.3f}" for r in res) + " |",
        "",
        f"Objects resting on other objects only: {tex['objects_on_objects_only']:.3f} of the objects.",
    ]
    md += [
        "",
        f"Command: `python benchmarks/dreamup3d_clutter_inputs.py --data {args.data} --split {args.split} "
        f"--scenes {args.scenes}`",
        "",
    ]
    (out / f"{name}.md").write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
