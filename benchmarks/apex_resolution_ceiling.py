"""What the scores of APEX can reach at a given label resolution: the ground truth itself, read at S x S and
scored against the native ground truth as APEX's labels are (no model involved).

    .venv/bin/python benchmarks/apex_resolution_ceiling.py [--data data/pushing] [--splits val,test]
        [--sizes 32,64,128] [--out benchmarks/results/apex_resolution_ceiling]

For each size S the native masks (128x128 in `pushing`) are resized to S x S by nearest at pixel centres
(`apex_tracker.data.resize_labels`, how the model-size ground truth is made) and upsampled back by nearest
(`apex_tracker.evaluate.upsample_labels`, what the model's labels go through before scoring), then scored with
the same functions as `python -m apex_tracker.evaluate`: ARI-FG (all frames, frames with one object, frames with
two or more), MSC-FG, full-image ARI with the arm as its own segment, and MOT over the objects. A perfect
segmentation at S x S scores these figures, so they bound any model whose labels are read at S x S. ARI-FG is
per frame: on a frame with one object it is 1 only when every object pixel has the same label, so a pixel lost
at an object's border costs the whole frame. Reading the ground truth is fine on the test split: nothing is chosen here.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def ceiling(split_dir: Path, size: int) -> dict[str, float]:
    """Scores of the ground truth read at size x size against the native ground truth, over one split."""
    from apex_tracker.data import resize_labels
    from apex_tracker.evaluate import ROBOT_LABEL, upsample_labels
    from workcell.metrics.segmentation import ari, ari_fg, msc
    from workcell.metrics.tracking import mot_scores

    rows: dict[str, list[float]] = {"ari_fg": [], "ari_fg_one_object": [], "ari_fg_two_plus": [], "msc_fg": [], "ari": []}
    mot = []
    files = sorted(split_dir.glob("*.npz"))
    for f in files:
        with np.load(f) as z:
            mask, robot = z["mask"].astype(np.int64), z["robot_mask"].astype(bool)
        with_robot = np.where(robot & (mask == 0), ROBOT_LABEL, mask)
        pred = upsample_labels(resize_labels(with_robot, size), mask.shape[-1])
        for t in range(mask.shape[0]):
            n_obj = len(np.unique(mask[t][mask[t] > 0]))
            if n_obj:
                a = ari_fg(mask[t], pred[t])
                rows["ari_fg"].append(a)
                rows["ari_fg_one_object" if n_obj == 1 else "ari_fg_two_plus"].append(a)
                rows["msc_fg"].append(msc(mask[t], pred[t], foreground_only=True))
            rows["ari"].append(ari(with_robot[t], pred[t]))
        mot.append((mask, np.where(pred == ROBOT_LABEL, 0, pred)))
    out = {k: float(np.mean(v)) if v else float("nan") for k, v in rows.items()}
    out["frames_one_object"] = float(len(rows["ari_fg_one_object"]))
    out["frames_two_plus"] = float(len(rows["ari_fg_two_plus"]))
    s = mot_scores(mot)
    out.update({"mot_mota": float(s.mota), "mot_matches": float(s.matches), "mot_misses": float(s.misses), "videos": float(len(files))})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=REPO / "data" / "pushing")
    p.add_argument("--splits", default="val,test")
    p.add_argument("--sizes", default="32,64,128")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "apex_resolution_ceiling")
    args = p.parse_args(argv)
    from tqdm import tqdm

    splits = [s for s in args.splits.split(",") if s]
    sizes = [int(s) for s in args.sizes.split(",") if s]
    for s in splits:
        if not (args.data / s).is_dir():
            print(f"error: {args.data / s}: no such split (workcell dataset generate pushing ...)", file=sys.stderr)
            return 2
    res = {f"{s}@{n}": ceiling(args.data / s, n) for s, n in tqdm([(s, n) for s in splits for n in sizes], desc="split@size")}
    cmd = "python benchmarks/apex_resolution_ceiling.py " + " ".join(argv if argv is not None else sys.argv[1:])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"command": cmd.strip(), "rows": res}, indent=1) + "\n")
    cols = [("ari_fg", "ARI-FG"), ("ari_fg_one_object", "ARI-FG, 1 object"), ("ari_fg_two_plus", "ARI-FG, 2+ objects"),
            ("msc_fg", "MSC-FG"), ("ari", "ARI"), ("mot_mota", "MOTA"), ("mot_matches", "Match %")]
    lines = ["# The ground truth read at S x S, scored against the native 128x128 ground truth", "",
             f"Command: `{cmd.strip()}`. No model: what a perfect segmentation at S x S scores (module docstring).", "",
             "| split @ S | videos | frames 1 obj. / 2+ | " + " | ".join(c for _, c in cols) + " |", "|---|---|---|" + "---|" * len(cols)]
    for k, r in res.items():
        lines.append(f"| {k} | {int(r['videos'])} | {int(r['frames_one_object'])} / {int(r['frames_two_plus'])} | "
                     + " | ".join(f"{r[c]:.3f}" for c, _ in cols) + " |")
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
