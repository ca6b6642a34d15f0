"""Ship a trained run: `python -m apex_tracker.card --run RUN --out models/apex_cpu [--eval test.json ...]`.

Writes OUT/model.pt (config + state_dict only, loadable with weights_only=True), OUT/config.json and
OUT/MODEL_CARD.md (data, preset, command, wall time, threads, iterations, validation and held-out
test metrics and the project's bars, taken from the run's checkpoints, the dataset's meta.json, the
given evaluation JSON files and the bench JSON; nothing typed in by hand but --command and --notes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from apex_tracker.checkpoint import INFERENCE_FIELDS, load_model, save_model, set_inference_options

# the thesis's APEX on P2D (Table 4.1 / 4.2, 128x128, 4 seeds, 4e4 iterations on a GPU)
THESIS = {"ari_fg": 0.89, "msc_fg": 0.73, "ari": 0.93, "msc": 0.80, "mot_mota": 50.5, "mot_motp": 83.2,
          "mot_matches": 79.7, "mot_false_positives": 29.2, "mot_misses": 20.0}

KEYS = [
    ("ari_fg", "ARI-FG", 0.8),
    ("msc_fg", "MSC-FG", 0.65),
    ("ari", "ARI (robot its own segment)", 0.85),
    ("msc", "MSC", None),
    ("ari_robot_as_bg", "ARI (robot as background)", None),
    ("mot_mota", "MOTA (objects)", 40.0),
    ("mot_motp", "MOTP (objects)", None),
    ("mot_id_switches_per_video", "ID switches per video", 1.0),
    ("mot_matches", "Match %", None),
    ("mot_false_positives", "FP %", None),
    ("mot_misses", "Miss %", None),
    ("mot_with_robot_mota", "MOTA (objects + arm as a track)", None),
    ("mot_arm_ignored_mota", "MOTA (objects; segments mostly on the arm ignored)", None),
    ("robot_segmented_rate", "arm segmented (frames with arm visible)", 0.8),
    ("robot_single_component_rate", "arm as one component IoU > 0.5", None),
]


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def _table(rows: dict[str, dict]) -> list[str]:
    names = list(rows)
    out = ["| metric | " + " | ".join(names) + " | thesis APEX | bar |", "|---|" + "---|" * len(names) + "---|---|"]
    for k, label, bar in KEYS:
        vals = [_fmt(rows[n].get(k)) for n in names]
        thesis = THESIS.get(k)
        out.append(f"| {label} | " + " | ".join(vals) + f" | {'' if thesis is None else thesis} | {'' if bar is None else bar} |")
    return out


def _bars(test: dict | None, fps: dict | None) -> list[str]:
    """The project's bars on the held-out test split, each met / NOT met."""
    out = ["| bar | measured | |", "|---|---|---|"]
    for k, label, bar in KEYS:
        if bar is None:
            continue
        v = None if test is None else test.get(k)
        lower_is_better = k == "mot_id_switches_per_video"
        if v is None or v != v:
            verdict = "not measured"
        else:
            verdict = "met" if (v <= bar if lower_is_better else v >= bar) else "NOT met"
            matches = test.get("mot_matches") if test is not None else None
            if lower_is_better and verdict == "met" and matches is not None and matches < 50.0:
                verdict = f"met only vacuously ({matches:.1f} % of the objects matched: few tracks to switch)"
        out.append(f"| {label} {'<=' if lower_is_better else '>='} {bar} | {_fmt(v)} | {verdict} |")
    if fps is not None:
        f = float(fps["fps_median"])
        out.append(f"| frames per second >= {fps['bar_fps']:.0f} (wall, `workcell bench apex --threads {fps['threads']}`) | "
                   f"{f:.1f} (from CPU time: {float(fps.get('fps_cpu_time', float('nan'))):.1f}) | {'met' if f >= fps['bar_fps'] else 'NOT met'} |")
    else:
        out.append("| frames per second >= 20 | - | not measured |")
    return out


def _data_lines(data: Path) -> list[str]:
    meta_p = data / "meta.json"
    if not meta_p.is_file():
        return [f"- data: `{data}` (no meta.json)"]
    meta = json.loads(meta_p.read_text())
    gen = meta.get("generator", {})
    lines = [f"- data: `{data}` ({meta.get('kind')}, objects '{meta.get('object_set')}', {gen.get('n_frames')}-frame videos "
             f"generated at {gen.get('resolution')}x{gen.get('resolution')}, commit {meta.get('code', {}).get('git_head', '?')[:7]})"]
    for name, sp in meta.get("splits", {}).items():
        wall = sum(float(r.get("wall_s", 0)) for r in sp.get("runs", []))
        lines.append(f"  - {name}: {sp.get('count')} videos, seeds from {sp.get('first_seed')}, generated in {wall / 60:.1f} min "
                     f"({len(sp.get('runs', []))} run(s), 1 worker)")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m apex_tracker.card", description=__doc__)
    p.add_argument("--run", type=Path, required=True, help="training run directory (best.pt, last.pt, log.jsonl)")
    p.add_argument("--out", type=Path, required=True, help="model directory to write")
    p.add_argument("--eval", type=Path, action="append", default=[], help="evaluation JSON (python -m apex_tracker.evaluate)")
    p.add_argument("--data", default="data/pushing", help="training data, as written in the card")
    p.add_argument("--bench", type=Path, default=None, help="apex_fps.json of `workcell bench apex`")
    p.add_argument("--test", default="test", help="split name of the held-out evaluation judged against the bars")
    p.add_argument("--command", default="", help="the training command(s), as written in the card")
    p.add_argument("--notes", default="", help="a paragraph of notes for the card")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"inference options written into the shipped config ({', '.join(INFERENCE_FIELDS)}), "
                        "e.g. the cpu preset's (compare them on val with benchmarks/compare_options.py)")
    args = p.parse_args(argv)
    best = torch.load(args.run / "best.pt", map_location="cpu", weights_only=True)
    last = torch.load(args.run / "last.pt", map_location="cpu", weights_only=True)
    model = load_model(args.run / "best.pt")
    trained = {k: getattr(model.cfg, k) for k in INFERENCE_FIELDS}
    set_inference_options(model, args.set)
    args.out.mkdir(parents=True, exist_ok=True)
    save_model(model, args.out / "model.pt")
    (args.out / "config.json").write_text(json.dumps(model.cfg.to_dict(), indent=2) + "\n")
    cfg = model.cfg
    val = best.get("val", {})
    evals, test = {}, None
    for e in args.eval:
        d = json.loads(e.read_text())
        evals[f"{d.get('split', e.stem)} ({int(d.get('videos', 0))} videos)"] = d
        if d.get("split") == args.test:
            test = d
    fps = json.loads(args.bench.read_text()) if args.bench is not None and args.bench.is_file() else None
    lines = [
        "# APEX, `cpu` preset (models/apex_cpu)",
        "",
        "Unsupervised: trained on RGB frames of pushing videos only; masks are read for validation/testing only.",
        "",
        *_data_lines(Path(args.data)),
        f"- model input: {cfg.image_size}x{cfg.image_size} (videos resized by area averaging); evaluation against the "
        "ground truth at the generated resolution (predictions upsampled, nearest)",
        f"- preset: `cpu` (`apex_tracker.config.PRESETS['cpu']`; full config in config.json), ablation: {cfg.ablation}",
        f"- command: {args.command or '`workcell train apex --config cpu ...`'}",
        f"- iterations: {max(int(last['iteration']), int(best.get('iteration', 0)))} run in total, this checkpoint from iteration {int(best.get('iteration', -1))} "
        f"(best validation score = mean of ARI-FG, MSC-FG, ARI)",
        f"- batch {cfg.batch_size} x {cfg.seq_len}-frame clips, Adam lr {cfg.lr}, bf16 autocast: {cfg.bf16} (requested; used where the CPU has native bf16, workcell.numerics), torch threads: {cfg.threads}",
        f"- wall time: {float(last['elapsed']) / 60:.0f} min of training on the shared 2-core CPU VM (one core's worth, "
        "jemalloc)",
        "- inference options (object filtering, label readout): " + ", ".join(
            f"{k} {getattr(cfg, k)}" + ("" if getattr(cfg, k) == trained[k] else f" (trained with {trained[k]})") for k in INFERENCE_FIELDS),
        "",
        "## Metrics",
        "",
    ]
    rows = {f"val (at selection, {int(val.get('videos', 0))} videos)": val, **evals}
    lines += _table(rows)
    lines += ["", "Definitions: docs/apex.md. Thesis APEX: Table 4.1/4.2 (P2D, 128x128, 4e4 iterations, batch 4, "
              "on a GPU; mean of 4 seeds; its ID switches are 0.2 %, not per video). MOT figures are percentages.", "",
              f"## Bars (held-out `{args.test}` split)", ""]
    lines += _bars(test, fps)
    lines += [""]
    if args.notes:
        lines += ["## Notes", "", args.notes, ""]
    (args.out / "MODEL_CARD.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
