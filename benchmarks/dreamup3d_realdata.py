"""Run DreamUp3D (and ObPose mode) and the geometric baseline on the REAL RGB-D frames in ../shared/realdata/.

    .venv/bin/python benchmarks/dreamup3d_realdata.py [--realdata ../shared/realdata] [--out benchmarks/results]
        [--checkpoint CKPT --name STEM]

Nothing is tuned on these frames (sim-trained model, default options). Frames are used in the camera
frame (T_world_camera unknown: the table frame comes from the RANSAC plane; the geometric baseline is
given the table frame of DreamUp3D's RANSAC plane as its world). Writes overlays
(benchmarks/results/<STEM>_<frame>.png) and benchmarks/results/<STEM>.json/.md (STEM: dreamup3d_realdata for the
shipped model) with
ARI-FG / MSC-FG where the folder has masks (m2t2-real4: pseudo-labels, not ground truth; graspnet: none).
The frames themselves are never copied into the repository.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pickle
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

REPO = Path(__file__).resolve().parents[1]


def frames(root: Path):
    """(name, RGBDFrame, label image or None)."""
    from workcell.records import CameraModel, RGBDFrame

    g = root / "graspnet-1frame"
    if (g / "color.png").exists():
        import scipy.io as sio

        rgb = np.array(Image.open(g / "color.png").convert("RGB"))
        m = sio.loadmat(g / "meta.mat")
        depth = (np.array(Image.open(g / "depth.png")).astype(np.float32) / float(m["factor_depth"].ravel()[0]))
        cam = CameraModel(rgb.shape[1], rgb.shape[0], m["intrinsic_matrix"].astype(float))
        yield "graspnet-1frame", RGBDFrame(rgb, depth, cam, None), None
    r = root / "m2t2-real4"
    for d in sorted(r.glob("0*")) if r.exists() else []:
        rgb = np.array(Image.open(d / "rgb.png").convert("RGB"))
        depth = np.load(d / "depth.npy").astype(np.float32)
        with open(d / "meta_data.pkl", "rb") as f:
            meta = pickle.load(f)  # trusted source (NVlabs sample data), documented in its README
        cam = CameraModel(rgb.shape[1], rgb.shape[0], np.asarray(meta["intrinsics"], float))
        seg = np.array(Image.open(d / "seg.png")).astype(np.int64)
        seg = np.where(seg >= 100, seg, 0)  # objects are 100 + k; table/robot/ground = background
        yield f"m2t2-{d.name}", RGBDFrame(rgb, depth, cam, None), seg


def overlay(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = rgb.astype(np.float32).copy()
    rng = np.random.default_rng(0)
    for v in np.unique(mask):
        if v == 0:
            continue
        col = rng.uniform(40, 255, 3)
        out[mask == v] = 0.45 * out[mask == v] + 0.55 * col
    return out.clip(0, 255).astype(np.uint8)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--realdata", default=str(REPO.parent / "shared" / "realdata"), help="realdata directory")
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results"), help="results directory")
    p.add_argument("--checkpoint", default=None, help="DreamUp3D model.pt (default: the shipped one)")
    p.add_argument("--name", default="dreamup3d_realdata", help="file stem of the table and the overlays")
    args = p.parse_args(argv)
    root = Path(args.realdata)
    if not root.exists():
        print(f"{root} is absent: nothing to do")
        return 0
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from workcell.errors import WorkcellError
    from workcell.metrics.segmentation import ari_fg, msc
    from workcell.pipelines import make_pipeline

    pipes = {"dreamup3d": make_pipeline("dreamup3d", checkpoint=args.checkpoint),
             "obpose": make_pipeline("obpose", checkpoint=args.checkpoint), "geometric": make_pipeline("geometric")}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, frame, seg in frames(root):
        row: dict = {"frame": name, "size": f"{frame.rgb.shape[1]}x{frame.rgb.shape[0]}", "has_masks": seg is not None}
        masks = {}
        T_cam_table = None
        for pname, pipe in pipes.items():
            pipe.reset()
            inp = frame
            if pname == "geometric" and frame.T_world_camera is None and T_cam_table is not None:
                # the baseline needs a camera pose to find the table: the table frame of DreamUp3D's own
                # RANSAC plane (geometric preprocessing, nothing learned) stands in for `world`
                inp = dataclasses.replace(frame, T_world_camera=np.linalg.inv(T_cam_table))
            t0 = time.perf_counter()
            try:
                est = pipe.process(inp)
                if pname == "dreamup3d" and "T_world_table" in est.extras:
                    T_cam_table = np.asarray(est.extras["T_world_table"], float)
            except WorkcellError as exc:
                row[pname] = {"error": f"{type(exc).__name__}: {exc}"}
                continue
            masks[pname] = est.instance_mask
            r = {"objects": len(est.objects), "seconds": round(time.perf_counter() - t0, 3)}
            if seg is not None:
                r["ari_fg"] = round(ari_fg(seg, est.instance_mask.astype(np.int64)), 4)
                r["msc_fg"] = round(msc(seg, est.instance_mask.astype(np.int64), foreground_only=True), 4)
            row[pname] = r
        rows.append(row)
        n = 1 + len(masks) + (seg is not None)
        fig, ax = plt.subplots(1, n, figsize=(4.2 * n, 3.0))
        ax[0].imshow(frame.rgb)
        ax[0].set_title(name)
        for a, (pname, m) in zip(ax[1:], masks.items()):
            a.imshow(overlay(frame.rgb, m))
            extra = f", ARI-FG {row[pname]['ari_fg']:.2f}" if seg is not None else ""
            a.set_title(f"{pname}: {row[pname]['objects']} obj.{extra}")
        if seg is not None:
            ax[-1].imshow(overlay(frame.rgb, seg))
            ax[-1].set_title("pseudo-label masks (not GT)")
        for a in ax:
            a.axis("off")
        fig.tight_layout()
        fig.savefig(out / f"{args.name}_{name}.png", dpi=80)
        plt.close(fig)
        print(json.dumps(row))
    (out / f"{args.name}.json").write_text(json.dumps({"frames": rows, "command": " ".join(sys.argv)}, indent=2) + "\n")
    model = args.checkpoint or "the shipped model"
    md = ["# DreamUp3D vs the geometric baseline on real RGB-D frames (no tuning on them)", "",
          f"Command: `{' '.join(['.venv/bin/python', 'benchmarks/dreamup3d_realdata.py'] + sys.argv[1:])}` ({model})", "",
          "| frame | pipeline | objects | ARI-FG | MSC-FG | s |", "|---|---|---|---|---|---|"]
    for row in rows:
        for pname in pipes:
            r = row.get(pname, {})
            if "error" in r:
                md.append(f"| {row['frame']} | {pname} | error: {r['error']} | | | |")
                continue
            md.append(f"| {row['frame']} | {pname} | {r.get('objects', '')} | {r.get('ari_fg', 'no masks')} | "
                      f"{r.get('msc_fg', '')} | {r.get('seconds', '')} |")
    for pname in pipes:  # the mean over the frames with masks, as the README quotes it
        scores = [row[pname]["ari_fg"] for row in rows if "ari_fg" in row.get(pname, {})]
        if scores:
            md.append(f"| mean of {len(scores)} frames with masks | {pname} | | {np.mean(scores):.4f} | "
                      f"{np.mean([row[pname]['msc_fg'] for row in rows if 'msc_fg' in row.get(pname, {})]):.4f} | |")
    md += ["", "m2t2 masks are pseudo-labels of unknown origin (see the folder README); graspnet has no masks.", ""]
    (out / f"{args.name}.md").write_text("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
