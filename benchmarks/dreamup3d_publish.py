"""Copy a trained DreamUp3D checkpoint into models/dreamup3d_cpu/ and write its MODEL_CARD.md.

    .venv/bin/python benchmarks/dreamup3d_publish.py --run runs/dreamup3d_cpu \
        [--eval reports/dreamup3d_test/metrics.json] [--eval-obpose reports/obpose_test/metrics.json]

The card records the data, preset, command, wall time, threads, iterations and the validation metrics
stored in the checkpoint by `workcell train dreamup3d`, plus held-out test metrics from `workcell evaluate`
reports when given. Only the weights + config travel (no optimiser state): a few MB.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _metrics_lines(path: Path, label: str) -> list[str]:
    m = json.loads(path.read_text())
    flat: list[str] = [f"### {label} (`{path}`)", "", "```json", json.dumps(m.get("metrics", m), indent=1)[:6000], "```", ""]
    return flat


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", default=str(REPO / "runs" / "dreamup3d_cpu"), help="training output directory")
    p.add_argument("--which", default="best", choices=("best", "last"), help="checkpoint to ship")
    p.add_argument("--out", default=str(REPO / "models" / "dreamup3d_cpu"), help="model directory")
    p.add_argument("--eval", default=None, help="metrics.json of `workcell evaluate ... --pred dreamup3d` (test split)")
    p.add_argument("--eval-obpose", default=None, help="metrics.json of the obpose evaluation")
    p.add_argument("--notes", default="", help="free text appended to the card")
    args = p.parse_args(argv)
    from dreamup3d_perception.checkpoint import read_checkpoint, save_checkpoint
    from dreamup3d_perception.config import DreamUp3DConfig
    from dreamup3d_perception.model import DreamUp3D

    run = Path(args.run)
    src = run / "best" / "model.pt" if args.which == "best" else run / "last.pt"
    payload = read_checkpoint(src)
    cfg = DreamUp3DConfig.from_dict(payload["config"])
    model = DreamUp3D(cfg)
    model.load_state_dict(payload["state_dict"])
    info = dict(payload.get("train_info", {}))
    if not info and "train_state" in payload:
        ts = payload["train_state"]
        info = {"iteration": ts.get("iteration"), "elapsed_s": ts.get("elapsed_s"), "threads": ts.get("threads")}
    out = Path(args.out)
    save_checkpoint(out / "model.pt", model, {"train_info": info})
    n_params = sum(p.numel() for p in model.parameters())
    log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines() if x.strip()] if (run / "log.jsonl").exists() else []
    vals = [x for x in log if "val" in x]
    card = [
        "# DreamUp3D, `cpu` preset (models/dreamup3d_cpu)", "",
        "Unsupervised object-centric 3D scene model (thesis ch. 6) trained WITHOUT labels on simulated table-top",
        "RGB-D scenes. Files: `model.pt` (`{config, state_dict}`, load with `torch.load(weights_only=True)` via",
        "`dreamup3d_perception.checkpoint.load_model`, which refuses a config that does not match the `cpu` preset),",
        "`config.json` (the same config).", "",
        "## Training",
        "- data: `data/tabletop` train split (sim_bridge tabletop generator, 128x128, 4 views, 2-4 objects),",
        "  first `--train-limit` scenes; all 4 views are model inputs in turn, and the surface / empty-space",
        "  queries of the losses come from all 4 views (inference uses one view). Masks, poses and names in the",
        "  files are never read by training (only rgb, depth, K, T_world_camera).",
        f"- preset: `cpu` ({n_params:,} parameters); bf16 autocast for the backbone/encoders/GRAFs, IC-SBP in fp32.",
        "- command: `nice -n 10 env LD_PRELOAD=libjemalloc.so.2 workcell train dreamup3d --config cpu --data data/tabletop "
        "--out runs/dreamup3d_cpu --train-limit 600 --max-minutes 100 [--resume]`",
        f"- iterations: {info.get('iteration')}, wall time: {float(info.get('elapsed_s') or 0) / 60:.1f} min, "
        f"torch threads: {info.get('threads')} (shared 2-core machine, about 7 concurrent jobs; the run was niced)",
        f"- selected by validation ARI-FG (val split, view 0, first {cfg.train.val_scenes} scenes): "
        f"{json.dumps({k: v for k, v in info.items() if k.startswith('val')})}", "",
        "## Validation history", "", "| iteration | minutes | val ARI-FG | val MSC-FG |", "|---|---|---|---|",
    ]
    t_of = {x["it"]: x.get("t") for x in log if "t" in x}
    for v in vals:
        t = t_of.get(v["it"])
        card.append(f"| {v['it']} | {'' if t is None else f'{t / 60:.1f}'} | {v['val']['val_ari_fg']:.3f} | {v['val']['val_msc_fg']:.3f} |")
    card += ["", "## Held-out test metrics", ""]
    if args.eval:
        card += _metrics_lines(Path(args.eval), "dreamup3d, test split")
    if args.eval_obpose:
        card += _metrics_lines(Path(args.eval_obpose), "obpose mode, test split")
    if not (args.eval or args.eval_obpose):
        card += ["(not evaluated yet: see docs/dreamup3d.md)", ""]
    card += ["## Reproduce", "", "```",
             "make setup",
             "workcell dataset generate tabletop --out data/tabletop --split all --workers 2",
             "nice -n 10 workcell train dreamup3d --config cpu --data data/tabletop --out runs/dreamup3d_cpu "
             "--train-limit 600 --max-minutes 100",
             "python benchmarks/dreamup3d_publish.py --run runs/dreamup3d_cpu",
             "workcell evaluate data/tabletop --pred dreamup3d --split test --option reconstruct=true -o reports/dreamup3d_test",
             "```", ""]
    if args.notes:
        card += ["## Notes", "", args.notes, ""]
    (out / "MODEL_CARD.md").write_text("\n".join(card))
    size = (out / "model.pt").stat().st_size
    print(f"wrote {out / 'model.pt'} ({size / 1e6:.2f} MB), config.json, MODEL_CARD.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
