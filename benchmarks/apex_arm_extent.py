"""How large the robot arm is in the pushing frames, against the largest box APEX may draw (``max_scale``).

    .venv/bin/python benchmarks/apex_arm_extent.py [--data data/pushing] [--split val] [--every 4]
        [--out benchmarks/results/apex_arm_extent_val]

No model: reads the ground-truth ``robot_mask`` of every ``--every``-th frame with at least 20 arm pixels (the
evaluator's ROBOT_MIN_PIXELS) and reports the width, height and larger side of the arm's bounding box, its pixel
count, and the share of frames where the larger side exceeds 0.3 (the shipped model's ``max_scale``) and 0.5 (the
first training stage's) of the image side. A component's box cannot be larger than ``max_scale`` times the image side, so
an arm larger than that is explained by several components: each is a false positive in the objects-only MOTA.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
MIN_PIXELS = 20  # apex_tracker.evaluate.ROBOT_MIN_PIXELS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=REPO / "data" / "pushing")
    p.add_argument("--split", default="val")
    p.add_argument("--every", type=int, default=4, help="every N-th frame of each video (default 4)")
    p.add_argument("--out", type=Path, default=None, help="result stem (default benchmarks/results/apex_arm_extent_<split>)")
    args = p.parse_args(argv)
    files = sorted((args.data / args.split).glob("video_*.npz"))
    if not files:
        raise SystemExit(f"{args.data / args.split}: no videos")
    w, h, px = [], [], []
    side = None
    for f in tqdm(files, desc="videos"):
        with np.load(f) as z:
            robot = z["robot_mask"]
        side = robot.shape[-1]
        for m in robot[:: args.every]:
            if m.sum() < MIN_PIXELS:
                continue
            ys, xs = np.nonzero(m)
            h.append(ys.max() - ys.min() + 1)
            w.append(xs.max() - xs.min() + 1)
            px.append(int(m.sum()))
    w, h = np.array(w), np.array(h)
    big = np.maximum(w, h)
    res = {
        "split": args.split, "videos": len(files), "frames": len(big), "image_side": side,
        "width_median": float(np.median(w)), "height_median": float(np.median(h)),
        "larger_side_median": float(np.median(big)), "pixels_median": float(np.median(px)),
        "share_larger_than_0.3": float(np.mean(big > 0.3 * side)),
        "share_larger_than_0.5": float(np.mean(big > 0.5 * side)),
    }
    out = args.out or REPO / "benchmarks" / "results" / f"apex_arm_extent_{args.split}"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(res, indent=2) + "\n")
    md = [
        f"# The robot arm's extent in the {args.split} frames (ground truth, no model)", "",
        f"Command: `python benchmarks/apex_arm_extent.py --split {args.split} --every {args.every}`; definitions: the script's docstring.", "",
        "| videos | frames | image side | arm width / height (median, px) | larger side (median) | pixels (median) | larger side > 0.3 of the image | > 0.5 |",
        "|---|---|---|---|---|---|---|---|",
        f"| {res['videos']} | {res['frames']} | {side} | {res['width_median']:.1f} / {res['height_median']:.1f} | {res['larger_side_median']:.1f} | "
        f"{res['pixels_median']:.0f} | {res['share_larger_than_0.3']:.2f} | {res['share_larger_than_0.5']:.2f} |", "",
    ]
    out.with_suffix(".md").write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
