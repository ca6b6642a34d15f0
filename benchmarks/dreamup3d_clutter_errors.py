"""Where DreamUp3D's segments go wrong on cluttered scenes: per ground-truth object, on the VALIDATION split.

    .venv/bin/python benchmarks/dreamup3d_clutter_errors.py --checkpoint CKPT [--pred dreamup3d|geometric]
        [--data data/clutter] [--split val] [--scenes 20] [--view 0] [--no-robot-state] [--option KEY=VALUE ...]
        [--out benchmarks/results/dreamup3d_clutter_errors_val]

For every object visible in view 0 (at least 50 pixels), its main label (the predicted label with most of its
pixels) decides its fate:
- **own**: the main label holds more of this object's pixels than of any other object's;
- **merged**: the main label holds more of another object's pixels (this object is absorbed into a neighbour);
- **missed**: more than half of the object's pixels are labelled background.
Split in rows by whether the object touches another one (the file's ``contacts``), whether it rests on the table,
its size, and by the colour contrast to the object it is merged with. Per frame: the labels used against K, the
labels whose pixels lie mostly on the robot or on the table, and the labels that hold two or more objects.
``--no-robot-state`` withholds the robot's joint state from the pipeline (the self-filter's effect).
Diagnostic only: nothing is chosen with it, and the masks are read here, never by the pipeline.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MIN_PIXELS = 50


def object_rows(mask: np.ndarray, robot: np.ndarray, pred: np.ndarray, rgb: np.ndarray, sample: dict) -> list[dict]:
    """(H, W) ground truth, robot mask, predicted labels and colour of one frame -> one row per visible object."""
    ids = [int(k) for k in np.asarray(sample["mask_ids"])]
    contacts = np.asarray(sample["contacts"], bool)
    on_table = np.asarray(sample["on_table"], bool)
    rows = []
    for j, o in enumerate(ids):
        mo = mask == o
        px = int(mo.sum())
        if px < MIN_PIXELS:
            continue
        labs, cnt = np.unique(pred[mo], return_counts=True)
        bg = float(cnt[labs == 0].sum()) / px
        fg = [(int(c), int(la)) for la, c in zip(labs, cnt) if la > 0]
        row = {"pixels": px, "touches": bool(contacts[j].any()), "on_table": bool(on_table[j]), "bg_share": bg}
        if bg > 0.5 or not fg:
            rows.append(row | {"fate": "missed"})
            continue
        main = max(fg)[1]
        owners, oc = np.unique(mask[pred == main], return_counts=True)
        obj = [(int(c), int(w)) for w, c in zip(owners, oc) if w > 0]
        owner = max(obj)[1] if obj else 0
        row["main_share"] = float(max(fg)[0]) / px
        if owner == o:
            rows.append(row | {"fate": "own"})
            continue
        mine = rgb[mo].reshape(-1, 3).mean(0)
        theirs = rgb[mask == owner].reshape(-1, 3).mean(0)
        k = ids.index(owner) if owner in ids else None
        rows.append(row | {"fate": "merged", "colour_diff": float(np.linalg.norm(mine - theirs) / 255.0),
                           "merged_with_contact": bool(k is not None and contacts[j, k])})
    return rows


def frame_row(mask: np.ndarray, robot: np.ndarray, pred: np.ndarray, n_slots: int) -> dict:
    labels = [int(la) for la in np.unique(pred) if la > 0]
    on_robot = on_table = multi = 0
    for la in labels:
        m = pred == la
        n = int(m.sum())
        if robot[m].mean() > 0.5:
            on_robot += 1
        elif (mask[m] == 0).mean() > 0.5:
            on_table += 1
        objs, cnt = np.unique(mask[m & (mask > 0)], return_counts=True)
        if int((cnt >= max(MIN_PIXELS, 0.2 * n)).sum()) >= 2:
            multi += 1
    n_obj = sum(int((mask == o).sum()) >= MIN_PIXELS for o in np.unique(mask[mask > 0]))
    return {"objects": n_obj, "labels": len(labels), "full": len(labels) >= n_slots, "on_robot": on_robot,
            "on_table": on_table, "holding_two_or_more": multi}


def summarise(rows: list[dict]) -> dict:
    n = len(rows)
    out = {"objects": n}
    for fate in ("own", "merged", "missed"):
        out[fate] = sum(r["fate"] == fate for r in rows) / n if n else float("nan")
    merged = [r for r in rows if r["fate"] == "merged"]
    out["merged_into_a_touching_object"] = (
        sum(r["merged_with_contact"] for r in merged) / len(merged) if merged else float("nan")
    )
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", type=Path, default=None, help="a DreamUp3D checkpoint (not for --pred geometric)")
    p.add_argument("--pred", default="dreamup3d", choices=["dreamup3d", "geometric"])
    p.add_argument("--data", type=Path, default=REPO / "data" / "clutter")
    p.add_argument("--split", default="val")
    p.add_argument("--scenes", type=int, default=20, help="first N scenes")
    p.add_argument("--view", type=int, default=0)
    p.add_argument("--no-robot-state", action="store_true", help="withhold the robot's joint state (no self-filter)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="a DreamUp3D inference option (dreamup3d_perception.config.ARCH_EXEMPT), e.g. kernel_sigma=0.12")
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "dreamup3d_clutter_errors_val")
    args = p.parse_args(argv)
    from tqdm import tqdm

    from workcell.datasets import load_split
    from workcell.datasets.loader import frame_from_sample
    from workcell.pipelines import make_pipeline

    opts: dict = {"checkpoint": str(args.checkpoint)} if args.pred == "dreamup3d" and args.checkpoint else {}
    for item in args.option:
        key, _, value = item.partition("=")
        opts[key] = json.loads(value) if value not in ("", "nan") else value
    pipe = make_pipeline(args.pred, **opts)
    n_slots = pipe.model.cfg.segmentation.n_slots if hasattr(pipe, "model") else 0
    ds = load_split(args.data, args.split)
    rows, frames = [], []
    for i, s in enumerate(tqdm(ds, total=min(len(ds), args.scenes), desc="scenes")):
        if i >= args.scenes:
            break
        frame = frame_from_sample(s, args.view)
        if args.no_robot_state:
            frame = replace(frame, robot=None)
        pipe.reset()
        pred = np.asarray(pipe.process(frame).instance_mask).astype(np.int64)
        mask, robot = s["mask"][args.view].astype(np.int64), s["robot_mask"][args.view].astype(bool)
        rows += object_rows(mask, robot, pred, s["rgb"][args.view].astype(float), s)
        frames.append(frame_row(mask, robot, pred, n_slots or 10**6))
    groups = {
        "all": rows,
        "touching another object": [r for r in rows if r["touches"]],
        "touching none": [r for r in rows if not r["touches"]],
        "resting on objects only": [r for r in rows if not r["on_table"]],
        "< 1000 px": [r for r in rows if r["pixels"] < 1000],
        ">= 1000 px": [r for r in rows if r["pixels"] >= 1000],
    }
    res = {k: summarise(v) for k, v in groups.items() if v}
    merged = [r["colour_diff"] for r in rows if r["fate"] == "merged"]
    fr = {k: float(np.mean([f[k] for f in frames])) for k in frames[0]}
    cmd = "python benchmarks/dreamup3d_clutter_errors.py " + " ".join(argv if argv is not None else sys.argv[1:])
    out = {"command": cmd.strip(), "n_slots": n_slots, "groups": res, "frames": fr,
           "merged_colour_diff_median": float(np.median(merged)) if merged else float("nan")}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_name(args.out.name + ".json").write_text(json.dumps(out, indent=1) + "\n")
    lines = [f"# {args.pred} segments on {args.data.name}/{args.split}, per ground-truth object (view {args.view})", "",
             f"Command: `{cmd.strip()}`. Definitions: the script's docstring.", "",
             "| objects | n | own | merged | missed | merged into a touching object |", "|---|---|---|---|---|---|"]
    for k, r in res.items():
        lines.append(f"| {k} | {r['objects']} | {r['own']:.2f} | {r['merged']:.2f} | {r['missed']:.2f} | "
                     f"{r['merged_into_a_touching_object']:.2f} |")
    lines += ["", f"Colour difference (RGB distance / 255) between a merged object and its absorber, median: "
              f"{out['merged_colour_diff_median']:.2f}.", "",
              "| per frame (mean) | objects | labels | labels = K | labels on the robot | labels on the table | "
              "labels holding 2+ objects |", "|---|---|---|---|---|---|---|",
              f"| K = {n_slots or '-'} | {fr['objects']:.1f} | {fr['labels']:.1f} | {fr['full']:.2f} | "
              f"{fr['on_robot']:.2f} | {fr['on_table']:.2f} | {fr['holding_two_or_more']:.2f} |"]
    args.out.with_name(args.out.name + ".md").write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out.with_name(args.out.name + '.json')} and .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
