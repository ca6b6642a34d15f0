"""Write a model directory: model.pt, config.json, train_log.jsonl and MODEL_CARD.md from a training run.

    python -m tool_synthesis.card --run runs/tool_synthesis_cpu --out models/tool_synthesis_cpu \
        [--bench benchmarks/results/tool_synthesis_test.json] [--command "..."]

The card states what the model is, the data, the recipe with the steps each stage reached in its time,
the validation figures of the chosen weights and, with --bench, the held-out Table 3.1 figures beside
the thesis's.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import torch

from tool_synthesis.bench import ROWS, THESIS

STAGE_TEXT = {
    "recon": "3D reconstruction (psi, psi'; eq. 3.2)",
    "driven": "task-driven: predictor (phi, sigma) with the tool model, L_recon + L_task (eq. 3.4)",
    "unaware": "task-unaware: predictor on the frozen tool model",
    "driven_imagined": "task-driven predictor, tool model frozen, also on imagined latents labelled by the trial",
    "unaware_imagined": "task-unaware predictor, likewise",
}


def card_text(run: Path, bench: dict | None, command: str) -> str:
    blob = torch.load(run / "model.pt", map_location="cpu", weights_only=True)
    cfg = blob["config"]
    state = blob["meta"].get("train", {})
    m, t, im = cfg["model"], cfg["train"], cfg["imagine"]
    lines = [
        "# tool_synthesis_cpu: tool imagination for reaching tasks (thesis ch. 3)",
        "",
        "A convolutional task encoder phi (64 x 64 top-down task image -> z_G, 64-d), a tool encoder psi (64 x 64",
        "RGB + silhouette of one view -> z_T, 64-d), a mesh decoder psi' (z_T -> the vertices of a strip template",
        f"of {m['mesh_segments']} segments, {4 * (m['mesh_segments'] + 1)} vertices, {8 * m['mesh_segments'] + 4} faces)"
        " and the three-layer classifier sigma",
        f"on [z_G, z_T] (hidden {m['classifier_hidden'][0]}, {m['classifier_hidden'][1]}). Two trained setups in one"
        " file: `task_driven` (what the node and `workcell imagine`",
        "use) and `task_unaware` (the thesis's ablation). Imagination: activation maximisation of z_T",
        f"({im['optimizer']}, lr {im['lr']}, at most {im['max_steps']} steps or sigma >= {im['threshold']}).",
        "",
        "## Data",
        "",
        "`workcell dataset generate tools --out data/tools --split all` (tool_synthesis.dataset): training and",
        "validation instances of the scenario types A-D, balanced per type and label; the labels come from",
        "the exact 2D reaching trial (tool_synthesis.feasibility). Type E is never seen in training.",
        "",
        "## Recipe (`workcell train tool_synthesis --config cpu`, one thread)",
        "",
        f"Batch {t['batch_size']}, Adam lr {t['lr']}; each stage stops at its step count or its time budget.",
        "The imagined stages refresh a pool every "
        f"{t['pool_every']} steps: {t['pool_size']} training tasks imagined from other training tools for "
        f"{t['pool_steps_min']}-{t['pool_steps_max']} steps and {t['pool_random']} latents drawn from the cube, each "
        f"judged by the trial on its decoded mesh (at most {t['pool_max']} kept; loss weight {t['w_imagined']}).",
        "",
        "| stage | what | steps reached | wall (s) | chosen weights (validation) |",
        "|---|---|---|---|---|",
    ]
    limits = {
        "recon": (t["recon_steps"], t["recon_budget_s"]),
        "driven": (t["driven_steps"], t["driven_budget_s"]),
        "unaware": (t["unaware_steps"], t["unaware_budget_s"]),
        "driven_imagined": (t["imagined_steps"], t["imagined_budget_s"]),
        "unaware_imagined": (t["imagined_steps"], t["imagined_budget_s"]),
    }
    log = []
    if (run / "train_log.jsonl").exists():
        log = [json.loads(x) for x in (run / "train_log.jsonl").read_text().splitlines() if x.strip()]
    for stage in STAGE_TEXT:
        rows = [r for r in log if r["stage"] == stage]
        if stage not in state.get("done", []):
            continue
        steps = max((r["step"] for r in rows), default=0)
        wall = state.get("elapsed", {}).get(stage, float("nan"))
        best = state.get("best", {}).get(stage, {})
        if stage == "recon":
            chosen = f"last; silhouette loss {best.get('val_sil', float('nan')):.3f}" if best else "-"
        elif stage.endswith("_imagined"):
            pools = [r for r in rows if "pool_pass" in r]
            last_val = [r for r in rows if "val_task" in r][-1:]
            chosen = (
                f"last; task loss {last_val[0]['val_task']:.3f}, accuracy {100 * last_val[0]['val_acc']:.1f} %; "
                f"{len(pools)} pools, {pools[-1]['pool']} latents, {100 * pools[-1]['pool_pass']:.0f} % pass the trial"
                if pools and last_val
                else "last"
            )
        else:
            chosen = (
                (
                    f"step {best.get('step')}: task loss {best.get('val_task', float('nan')):.3f}, accuracy "
                    f"{100 * best.get('val_acc', float('nan')):.1f} %"
                )
                if best
                else "-"
            )
        lines.append(
            f"| {stage} | {STAGE_TEXT[stage]} | {steps} of {limits[stage][0]} | {wall:.0f} of "
            f"{limits[stage][1]:.0f} | {chosen} |"
        )
    tm = bench.get("timing_one_imagination") if bench else None
    if bench:
        lines += [
            "",
            "## Held-out test tasks (thesis Table 3.1)",
            "",
            f"`{bench['command']}`; success in % +- the 95 % interval; the thesis in brackets.",
            "",
            "| | " + " | ".join(r.replace(".", " ").replace("_", "-") for r in ROWS) + " |",
            "|---|" + "---|" * len(ROWS),
        ]
        for s in list(bench["selection"]["task_driven"]):
            cells = []
            for row in ROWS:
                head, _, tail = row.partition(".")
                r = bench[head][tail][s]
                ref = THESIS[row].get(s)
                cells.append(
                    f"{r['success_pct']:.1f} +- {r['ci95_pct']:.1f} ({ref[0]:.1f})"
                    if ref
                    else f"{r['success_pct']:.1f} +- {r['ci95_pct']:.1f}"
                )
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        if tm:
            lines += [
                "",
                f"One imagination on one thread: mean {tm['mean_s']:.2f} s, max {tm['max_s']:.2f} s "
                f"({tm['tasks']} tasks).",
            ]
    lines += ["", "## Limitations", ""]
    if bench:
        e_d, e_t = bench["imagination"]["task_driven"].get("E"), THESIS["imagination.task_driven"]["E"]
        tot_d, tot_u = bench["imagination"]["task_driven"]["total"], bench["imagination"]["task_unaware"]["total"]
        if e_d:
            lines += [
                f"- Type E (never in training) is imagined for in {e_d['success_pct']:.1f} % of its tasks against the"
                f" thesis's {e_t[0]:.1f} %: the predictor",
                "  is trained on A-D only and the imagined-latent stages imagine A-D tasks only.",
            ]
        lines += [
            f"- Task-driven imagination ({tot_d['success_pct']:.1f} %) is above task-unaware "
            f"({tot_u['success_pct']:.1f} %) by less than",
            "  their 95 % intervals; the imagined-latent stages lift both.",
        ]
        if tm:
            lines += [
                f"- The slowest timed imagination ({tm['max_s']:.1f} s) ran its full {bench['imagine']['max_steps']}"
                " steps; the time scales with the steps, and the",
                "  machine's load adds to it (`workcell bench tool_synthesis` times single imaginations).",
            ]
    lines += [
        "- Tools are sticks and hooks of one thickness; the decoder deforms a strip, so it cannot make a tool of",
        "  another topology (the thesis's T-shape is out of reach).",
        "- The task image must be drawn as the dataset draws it (64 x 64, 2.5 cm per pixel, the boundary at the",
        "  bottom); it is not a camera image.",
        "- The trial is geometric (top-down, rigid placement); it does not simulate contact forces or the arm.",
        "- The stages are time-budgeted: on a busier machine they reach fewer steps and the weights differ.",
        "",
        f"Made by: `{command}`.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--bench", type=Path, default=None)
    p.add_argument("--command", default="scripts/reproduce_models.sh tool_synthesis")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in ("model.pt", "config.json", "train_log.jsonl"):
        if (args.run / name).resolve() != (args.out / name).resolve():
            shutil.copy(args.run / name, args.out / name)
    bench = json.loads(args.bench.read_text()) if args.bench else None
    (args.out / "MODEL_CARD.md").write_text(card_text(args.run, bench, args.command))
    print(f"{args.out}: model.pt, config.json, train_log.jsonl, MODEL_CARD.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
