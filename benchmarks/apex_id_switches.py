"""Where APEX's remaining ID switches come from, on the VALIDATION split (diagnostic only: nothing is chosen with it).

    .venv/bin/python benchmarks/apex_id_switches.py [--checkpoint models/apex_cpu/model.pt] [--data data/pushing]
        [--split val] [--limit N] [--set KEY=VALUE ...] [--out benchmarks/results/apex_id_switches_val]

The published labels of every video (as `python -m apex_tracker.evaluate` reads them: ground truth at the native
resolution, labels upsampled to it) go through the project's mask MOT evaluator (workcell.metrics.tracking,
py-motmetrics; one accumulator per video). Each SWITCH event (a ground-truth object matched to another predicted id
than at its last match) is sorted by what happened to the two ids in that frame:
- `old id gone, new id new`: the id the object had is not published in the frame, and the one it has now is
  published for the first time in the video: the object's segment was dropped and rediscovered, or its id changed
  with no track carrying it over;
- `old id gone, new id older`: the old id is not published, and the object is now covered by a segment that was
  published before (another track took the object over);
- `old id still published`: the old id is published elsewhere in the frame (a group split, or two ids swapped).
Each also says whether the object was matched in the frame before (`after a gap`: missed or out of view in
between).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
KINDS = ("old id gone, new id new", "old id gone, new id older", "old id still published")


def classify_switches(events) -> list[tuple[str, bool]]:  # noqa: ANN001 (a motmetrics mot_events DataFrame)
    """(kind, after a gap) of each SWITCH event of one video's motmetrics ``mot_events``."""
    ev = events.reset_index()
    seen: set[float] = set()  # predicted ids published in earlier frames
    last_match: dict[float, tuple[int, float]] = {}  # object id -> (frame, predicted id) of its last match
    out = []
    for frame, rows in ev.groupby("FrameId", sort=True):
        published = set(rows.loc[rows["Type"].isin(("MATCH", "SWITCH", "FP")), "HId"].dropna())
        for _, r in rows[rows["Type"].isin(("MATCH", "SWITCH"))].iterrows():
            if r["Type"] == "SWITCH" and r["OId"] in last_match:
                f_prev, h_old = last_match[r["OId"]]
                if h_old in published:
                    kind = KINDS[2]
                elif r["HId"] in seen:
                    kind = KINDS[1]
                else:
                    kind = KINDS[0]
                out.append((kind, f_prev != frame - 1))
            last_match[r["OId"]] = (frame, r["HId"])
        seen |= published
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=str(REPO / "models" / "apex_cpu" / "model.pt"))
    p.add_argument("--data", default=str(REPO / "data" / "pushing"))
    p.add_argument("--split", default="val", help="val (default); a diagnostic belongs on val, not test")
    p.add_argument("--limit", type=int, default=None, help="first N videos only")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="inference option (repeatable)")
    p.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "apex_id_switches_val"))
    args = p.parse_args(argv)
    import torch
    from tqdm import tqdm

    from apex_tracker.checkpoint import load_model, set_inference_options
    from apex_tracker.data import VideoFolder
    from apex_tracker.evaluate import predict_video, upsample_labels
    from workcell.metrics.tracking import MOTEvaluator

    torch.set_num_threads(1)
    split_dir = Path(args.data) / args.split
    if not split_dir.is_dir():
        print(f"error: {split_dir}: no such split (workcell dataset generate pushing ...)", file=sys.stderr)
        return 2
    model = load_model(args.checkpoint)
    set_inference_options(model, args.set)
    videos = VideoFolder(split_dir, model.cfg.image_size, limit=args.limit).videos
    counts: Counter = Counter()
    n_videos = n_switches = 0
    for v in tqdm(videos, desc="videos", unit="video"):
        with np.load(split_dir / f"{v.name}.npz") as z:
            mask, rgb_full = z["mask"], z["rgb"]
        _, tracks = predict_video(model, v.rgb, rgb_full)
        tracks = upsample_labels(tracks, mask.shape[-1])
        ev = MOTEvaluator()
        ev.start_video()
        for t in range(len(mask)):
            ev.add_label_frame(mask[t], tracks[t])
        found = classify_switches(ev.acc.mot_events)
        counts.update(found)
        n_switches += len(found)
        n_videos += 1
    rows = [{"kind": k, "after_gap": g, "switches": counts[(k, g)], "per_video": counts[(k, g)] / max(n_videos, 1)}
            for k in KINDS for g in (False, True)]
    res = {"command": "python benchmarks/apex_id_switches.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "checkpoint": args.checkpoint, "split": args.split, "videos": n_videos, "switches": n_switches,
           "switches_per_video": n_switches / max(n_videos, 1), "rows": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(res, indent=2) + "\n")
    md = [f"# APEX ID switches by kind ({args.split}, {n_videos} videos)", "",
          f"Command: `{res['command']}`; {n_switches} switches, {res['switches_per_video']:.3f} per video.", "",
          "| kind | object matched in the frame before | switches | per video |", "|---|---|---|---|"]
    md += [f"| {r['kind']} | {'no (after a gap)' if r['after_gap'] else 'yes'} | {r['switches']} | {r['per_video']:.3f} |"
           for r in rows]
    out.with_suffix(".md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
