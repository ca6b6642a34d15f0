"""Where tool imagination's error can come from: the decoder or the predictor.

    python benchmarks/tool_synthesis_breakdown.py [--checkpoint models/tool_synthesis_cpu/model.pt]
        [--data data/tools] [--out benchmarks/results/tool_synthesis_breakdown]

For each test task of each scenario type, the kit's suitable tool and the imagination's warm-start tool
are encoded by psi and decoded by psi'; the decoded meshes are judged by the trial, and sigma scores
each latent. When the decoded suitable tools pass and imagined tools with a high sigma fail, the error
is the predictor's off the encoder's latents, not the decoder's. Writes OUT.json and OUT.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from tool_synthesis.bench import _task_batch, _tool_batch, select_instances, warm_start_index
from tool_synthesis.checkpoint import load_model
from tool_synthesis.dataset import load_split
from tool_synthesis.feasibility import check
from tool_synthesis.geometry import Mesh
from tool_synthesis.scenarios import SCENARIOS


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, default=None, help="model.pt (default: the shipped model)")
    p.add_argument("--data", type=Path, default=Path("data/tools"), help="tools dataset with a test split")
    p.add_argument("--instances", type=int, default=250, help="test tasks per scenario type")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/tool_synthesis_breakdown"))
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    _, models = load_model(args.checkpoint)
    split = load_split(args.data, "test")
    keep = select_instances(split, args.instances)
    a = {k: v[keep] for k, v in split.arrays.items()}
    tasks = [split.tasks()[i] for i in keep]
    scen = a["scenario"].astype(str)
    rows = np.arange(len(tasks))
    out: dict = {"checkpoint": str(args.checkpoint or "shipped"), "data": str(args.data), "setups": {}}
    for setup, model in models.items():
        faces = model.faces.numpy()
        res: dict = {}
        with torch.no_grad():
            zg = model.encode_task(_task_batch(a["task_image"]))
            for role, idx in (("suitable", a["kit_suitable"]), ("warm_start", warm_start_index(a))):
                zt = model.encode_tool(_tool_batch(a["kit_rgb"][rows, idx], a["kit_sil"][rows, idx]))
                verts = model.decode(zt).double().numpy()
                sigma = model.success(zg, zt).numpy()
                ok = np.array([check(Mesh(verts[j], faces), tasks[j]).success for j in rows])
                for s in [*SCENARIOS, "total"]:
                    k = (scen == s) if s != "total" else np.ones(len(rows), bool)
                    if k.any():
                        res.setdefault(s, {})[role] = {
                            "decoded_passes_pct": 100 * float(ok[k].mean()),
                            "sigma_mean": float(sigma[k].mean()),
                        }
        out["setups"][setup] = res
    lines = [
        "# Tool synthesis: decoder and predictor on the test kits",
        "",
        f"Command: `python benchmarks/tool_synthesis_breakdown.py --data {args.data}`",
        "",
        "Per scenario type: the share of decoded kit tools that pass the trial (psi then psi', judged on the mesh) "
        "and sigma's mean score of their latents for the task.",
        "",
        "| setup | type | suitable tool: decoded passes | sigma | warm-start tool: decoded passes | sigma |",
        "|---|---|---|---|---|---|",
    ]
    for setup, res in out["setups"].items():
        for s, r in res.items():
            su, ws = r["suitable"], r["warm_start"]
            lines.append(
                f"| {setup} | {s} | {su['decoded_passes_pct']:.1f} % | {su['sigma_mean']:.3f} | "
                f"{ws['decoded_passes_pct']:.1f} % | {ws['sigma_mean']:.3f} |"
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(out, indent=2) + "\n")
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print(f"{args.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
