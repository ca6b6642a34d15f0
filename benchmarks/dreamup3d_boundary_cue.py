"""How well the surface cue of the IC-SBP affinity objective (dreamup3d_perception.boundary) marks object
boundaries, on the VALIDATION split of the clutter data.

    .venv/bin/python benchmarks/dreamup3d_boundary_cue.py [--data data/clutter] [--split val] [--scenes 20]
        [--preset clutter_cpu] [--out benchmarks/results/dreamup3d_boundary_cue_val]

For view 0 of each scene, the model's input points (the preset's preprocessing, with the robot's joint state) and
their neighbour pairs within the cue's radius. Each pair either lies on one object or spans two (the masks,
read here only). Reported: the share of pairs that span two objects (the base rate), the cue's precision (cut
pairs that span two objects) and recall (spanning pairs that are cut), and the share of joined pairs on one
object. Diagnostic only: the cue's thresholds are geometric constants, and nothing is chosen with this.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=REPO / "data" / "clutter")
    p.add_argument("--split", default="val")
    p.add_argument("--scenes", type=int, default=20, help="first N scenes")
    p.add_argument("--preset", default="clutter_cpu")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "dreamup3d_boundary_cue_val")
    args = p.parse_args(argv)
    import torch
    from tqdm import tqdm

    from dreamup3d_perception.boundary import surface_pairs
    from dreamup3d_perception.config import PRESETS
    from dreamup3d_perception.preprocess import prepare_input, to_table
    from workcell.datasets import load_split
    from workcell.datasets.loader import frame_from_sample

    cfg = PRESETS[args.preset]()
    ds = load_split(args.data, args.split)
    tot = {"pairs": 0, "spanning": 0, "cut": 0, "cut_spanning": 0, "join": 0, "join_same": 0}
    for i, s in enumerate(tqdm(ds, total=min(len(ds), args.scenes), desc="scenes")):
        if i >= args.scenes:
            break
        frame = frame_from_sample(s, 0)
        mi = prepare_input(
            frame, cfg.preprocess, np.random.default_rng(0), stride=cfg.preprocess.pixel_stride, robot=frame.robot
        )
        gt = s["mask"][0].astype(np.int64).reshape(-1)[mi.point_index]
        cam = to_table(frame.T_world_camera[:3, 3][None], mi.T_world_table)[0]
        nbr, join, cut = surface_pairs(
            torch.as_tensor(mi.points[None], dtype=torch.float32), torch.as_tensor(cam[None], dtype=torch.float32)
        )
        nbr, join, cut = nbr[0].numpy(), join[0].numpy(), cut[0].numpy()
        gi, gj = np.broadcast_to(gt[:, None], nbr.shape), gt[nbr]
        obj = (gi > 0) & (gj > 0)  # pairs of object points (the table's and robot's remnants are left out)
        span = obj & (gi != gj)
        near = obj & (join | cut)
        tot["pairs"] += int(near.sum())
        tot["spanning"] += int((span & near).sum())
        tot["cut"] += int((cut & obj).sum())
        tot["cut_spanning"] += int((cut & span).sum())
        tot["join"] += int((join & obj).sum())
        tot["join_same"] += int((join & obj & ~span).sum())
    res = {
        "scenes": min(len(ds), args.scenes),
        "pairs": tot["pairs"],
        "spanning_share": tot["spanning"] / max(tot["pairs"], 1),
        "cut_share": tot["cut"] / max(tot["pairs"], 1),
        "cut_precision": tot["cut_spanning"] / max(tot["cut"], 1),
        "cut_recall": tot["cut_spanning"] / max(tot["spanning"], 1),
        "join_purity": tot["join_same"] / max(tot["join"], 1),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(res, indent=2) + "\n")
    lines = [
        f"# The surface cue on {args.split} ({res['scenes']} scenes, view 0, preset {args.preset})",
        "",
        f"Command: `.venv/bin/python benchmarks/dreamup3d_boundary_cue.py --split {args.split} --scenes {args.scenes}`",
        "",
        "| neighbour pairs of object points | pairs spanning two objects | pairs cut | cut precision | cut recall "
        "| joined pairs on one object |",
        "|---|---|---|---|---|---|",
        f"| {res['pairs']} | {res['spanning_share']:.3f} | {res['cut_share']:.3f} | {res['cut_precision']:.3f} "
        f"| {res['cut_recall']:.3f} | {res['join_purity']:.3f} |",
        "",
        f"A cut pair spans two objects {res['cut_precision'] / max(res['spanning_share'], 1e-9):.0f} times as often as a "
        "neighbour pair at large; most cut pairs still lie on one object (curved and thin objects, noisy normals), "
        "and the objective's other terms hold an object together against them.",
        "",
    ]
    args.out.with_suffix(".md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
