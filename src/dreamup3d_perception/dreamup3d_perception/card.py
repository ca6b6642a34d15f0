"""Ship a trained DreamUp3D run: the weights without optimiser state, and a model card.

    python -m dreamup3d_perception.card --run runs/dreamup3d_cpu --out models/dreamup3d_cpu \\
        --eval reports/dreamup3d_tabletop_test --eval reports/obpose_tabletop_test ...
    python -m dreamup3d_perception.card --run runs/dreamup3d_clutter_cpu --which best \\
        --out models/dreamup3d_clutter_cpu --data data/clutter --kind clutter --eval reports/dreamup3d_clutter_test

Writes OUT/model.pt (config + state_dict + train_info; ``torch.load(weights_only=True)``),
OUT/config.json and OUT/MODEL_CARD.md: data, preset, command, wall time, threads, iterations,
the validation metrics logged during training and the held-out metrics of each ``--eval`` report
directory (the metrics.json that ``workcell evaluate`` writes), next to the target bars of the data kind
(``BARS``: tabletop, clutter).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from dreamup3d_perception.checkpoint import read_checkpoint, save_checkpoint
from dreamup3d_perception.config import DreamUp3DConfig
from dreamup3d_perception.model import DreamUp3D

# per data kind: (dotted key suffix in the metrics.json of `workcell evaluate`, bar text, predicate)
BARS: dict[str, list[tuple[str, str, Any]]] = {
    "tabletop": [
        ("segmentation.ari_fg.mean", "ARI-FG >= 0.85", lambda v: v >= 0.85),
        ("segmentation.msc_fg.mean", "MSC-FG >= 0.8", lambda v: v >= 0.8),
        ("pose.acc@0.5", "box IoU accuracy at 0.5 >= 0.6", lambda v: v >= 0.6),
        ("matching.accuracy_cosine_pct", "matching accuracy (cosine) >= 80%", lambda v: v >= 80.0),
        ("reconstruction.gt_to_recon_mean_m.mean", "GT-to-reconstruction mean <= 0.01 m", lambda v: v <= 0.01),
    ],
    "clutter": [  # issue 28: the clutter test split, 6-12 objects
        ("segmentation.ari_fg.mean", "ARI-FG >= 0.90", lambda v: v >= 0.90),
        ("segmentation.msc_fg.mean", "MSC-FG >= 0.80", lambda v: v >= 0.80),
        ("pose.acc@0.5", "box IoU accuracy at 0.5 >= 0.6", lambda v: v >= 0.6),
        ("pose.acc@0.7", "box IoU accuracy at 0.7 >= 0.2", lambda v: v >= 0.2),
    ],
}


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _find(flat: dict[str, Any], name: str) -> Any:
    """The value whose key is ``name`` or ends with ``.name``."""
    if name in flat:
        return flat[name]
    for k, v in flat.items():
        if k.endswith("." + name):
            return v
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m dreamup3d_perception.card",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--run", type=Path, required=True, help="training output directory (has last.pt, log.jsonl)")
    p.add_argument(
        "--which",
        choices=("last", "best"),
        default="last",
        help="last.pt (default) or best/model.pt (best validation ARI-FG)",
    )
    p.add_argument("--out", type=Path, required=True, help="model directory to write (models/dreamup3d_cpu)")
    p.add_argument("--eval", type=Path, action="append", default=[], help="a `workcell evaluate` report directory")
    p.add_argument("--data", default="data/tabletop", help="training data, as written in the card")
    p.add_argument(
        "--kind",
        choices=sorted(BARS),
        default="tabletop",
        help="the dataset kind of --data: its generate command and the bars in the card (default tabletop)",
    )
    p.add_argument("--command", default="", help="the training command, as written in the card")
    p.add_argument("--notes", default="", help="a paragraph of notes for the card")
    p.add_argument("--no-weights", action="store_true", help="only rewrite the card")
    args = p.parse_args(argv)

    src = args.run / "last.pt" if args.which == "last" else args.run / "best" / "model.pt"
    payload = read_checkpoint(src)
    cfg = DreamUp3DConfig.from_dict(payload["config"])
    ts = payload.get("train_state", {}) or payload.get("train_info", {})
    info = {
        "iteration": int(ts.get("iteration", 0)),
        "elapsed_s": float(ts.get("elapsed_s", 0.0)),
        "threads": int(ts.get("threads", 1)),
        "source": str(src),
    }
    if not args.no_weights:
        model = DreamUp3D(cfg)
        model.load_state_dict(payload["state_dict"])
        save_checkpoint(args.out / "model.pt", model, {"train_info": info})
    vals = []
    log = args.run / "log.jsonl"
    if log.is_file():
        for line in log.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "val" in rec:
                vals.append((rec["it"], rec["val"]))

    size_mb = (args.out / "model.pt").stat().st_size / 1e6 if (args.out / "model.pt").is_file() else float("nan")
    lines = [
        f"# DreamUp3D `{cfg.preset}` model card",
        "",
        "Unsupervised: trained from RGB-D views and camera poses only; no masks, boxes or labels are used "
        "in training (the ground truth in the dataset is read only by the evaluation).",
        "",
        "| | |",
        "|---|---|",
        f"| preset | `{cfg.preset}` (src/dreamup3d_perception/dreamup3d_perception/config.py) |",
        f"| training data | `{args.data}` train split (`workcell dataset generate {args.kind}`) |",
        f"| command | `{args.command or 'workcell train dreamup3d --config ' + cfg.preset}` |",
        f"| iterations | {info['iteration']} (batch {cfg.train.batch_size}) |",
        f"| training wall time | {info['elapsed_s'] / 60:.1f} min on {info['threads']} thread(s), 2-core CPU machine |",
        f"| weights | model.pt, {size_mb:.1f} MB, `torch.load(weights_only=True)`; checked against the preset on load |",
        "",
    ]
    if vals:
        lines += [
            f"## Validation during training (val split, view 0, first {cfg.train.val_scenes} scenes)",
            "",
            "| iteration | ARI-FG | MSC-FG | objects/scene |",
            "|---|---|---|---|",
        ]
        step = max(1, len(vals) // 10)
        for it, v in vals[::step] + ([vals[-1]] if (len(vals) - 1) % step else []):
            lines.append(
                f"| {it} | {v.get('val_ari_fg', float('nan')):.3f} | {v.get('val_msc_fg', float('nan')):.3f} | "
                f"{v.get('val_objects', float('nan')):.2f} |"
            )
        lines.append("")
    if args.eval:
        lines += ["## Held-out evaluation (`workcell evaluate`, test splits: seeds disjoint from training)", ""]
        for d in args.eval:
            mfile = d / "metrics.json"
            if not mfile.is_file():
                print(f"warning: {mfile} missing", file=sys.stderr)
                continue
            flat = _flatten(json.loads(mfile.read_text()))
            lines += [f"### {d.name}", ""]
            rows = [(k, v) for k, v in flat.items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
            lines += ["| metric | value |", "|---|---|"] + [f"| {k} | {v:.4g} |" for k, v in rows[:40]]
            for key, text, ok in BARS[args.kind]:
                v = _find(flat, key)
                if isinstance(v, (int, float)):
                    lines.append(f"| **bar: {text}** | {'met' if ok(float(v)) else 'NOT met'} ({v:.4g}) |")
            lines.append("")
    if args.notes:
        lines += ["## Notes", "", args.notes, ""]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "MODEL_CARD.md").write_text("\n".join(lines))
    print(f"wrote {args.out / 'MODEL_CARD.md'}" + ("" if args.no_weights else f" and {args.out / 'model.pt'}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
