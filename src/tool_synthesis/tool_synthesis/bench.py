"""Thesis Table 3.1 on held-out test instances: tool selection and tool imagination, per scenario type A-E.

    workcell bench tool_synthesis [--data DIR] [--instances 250] [--out benchmarks/results/tool_synthesis_test]

- Tool selection: each test task comes with a toolkit of three tools of which exactly one passes the
  trial; a setup succeeds when sigma scores that tool highest (task-driven and task-unaware models).
- Tool imagination: from the kit's first unsuitable tool (the same warm start for every method),
  activation maximisation with the task-unaware and the task-driven model, and the random walk in the
  task-driven latent space, each for at most ``max_steps`` steps or until sigma reaches the threshold;
  the decoded mesh is judged by the same trial as the dataset's labels (``feasibility.check``).
- Figures: success rates with the thesis's 95 % interval (1.96 standard errors of the mean); the
  time of one imagination (encode, optimise, decode; one instance on one thread) for a sample of tasks.

Without ``--data`` the test split is generated (``--instances`` per type) into ``--cache`` first.
Writes PATH.json (keys ``selection.task_driven``, ``selection.task_unaware``, ``imagination.random_walk``,
``imagination.task_unaware``, ``imagination.task_driven``, each per scenario and ``total``), PATH.md and
PATH_morph.png (imaginations of the first tasks, as in thesis Fig. 3.4).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from tool_synthesis.checkpoint import load_model
from tool_synthesis.config import ImagineConfig
from tool_synthesis.dataset import load_split
from tool_synthesis.feasibility import check
from tool_synthesis.geometry import Mesh
from tool_synthesis.imagine import imagine_latents
from tool_synthesis.scenarios import SCENARIOS
from workcell.errors import DatasetError

THESIS = {  # Table 3.1: mean and 95 % interval, per scenario and total
    "selection.task_unaware": {
        "A": (88.8, 3.9),
        "B": (96.4, 2.3),
        "C": (96.4, 2.3),
        "D": (96.8, 2.2),
        "E": (87.2, 4.1),
        "total": (93.1, 1.4),
    },
    "selection.task_driven": {
        "A": (90.8, 3.6),
        "B": (97.6, 1.9),
        "C": (97.2, 2.1),
        "D": (98.4, 1.6),
        "E": (87.6, 4.1),
        "total": (94.3, 1.3),
    },
    "imagination.random_walk": {
        "A": (3.6, 2.3),
        "B": (5.6, 2.9),
        "C": (23.6, 5.3),
        "D": (2.4, 1.9),
        "E": (13.6, 4.3),
        "total": (9.8, 1.7),
    },
    "imagination.task_unaware": {
        "A": (55.6, 6.2),
        "B": (42.0, 6.1),
        "C": (56.8, 6.1),
        "D": (75.2, 5.4),
        "E": (88.4, 4.0),
        "total": (63.6, 2.7),
    },
    "imagination.task_driven": {
        "A": (96.4, 2.3),
        "B": (78.8, 5.1),
        "C": (76.4, 5.3),
        "D": (81.2, 4.8),
        "E": (86.4, 4.3),
        "total": (83.8, 2.0),
    },
}
ROWS = list(THESIS)
DEFAULT_OUT = Path("benchmarks/results/tool_synthesis_test")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, default=None, help="tools dataset with a test split (default: generate one)")
    p.add_argument("--cache", type=Path, default=Path("data/tools_bench"), help="where the generated test split goes")
    p.add_argument("--instances", type=int, default=250, help="test tasks per scenario type (default 250)")
    p.add_argument("--checkpoint", type=Path, default=None, help="model.pt (default: the shipped model)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="writes OUT.json, OUT.md, OUT_morph.png")
    p.add_argument(
        "--max-steps", type=int, default=None, help="imagination steps at most (default: the model's, 10,000)"
    )
    p.add_argument("--batch", type=int, default=250, help="instances imagined at once")
    p.add_argument("--timing-tasks", type=int, default=10, help="tasks timed one at a time (0 = none)")
    p.add_argument(
        "--timing-only",
        action="store_true",
        help="only time single imaginations of the first --timing-tasks tasks (writes OUT.json, OUT.md)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the random walk")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")


def interval(successes: np.ndarray) -> dict[str, float]:
    """Success rate (%) and the 95 % interval half-width (1.96 standard errors, as the thesis reports)."""
    s = np.asarray(successes, dtype=float)
    n = len(s)
    p = float(s.mean()) if n else float("nan")
    return {
        "n": n,
        "success_pct": 100 * p,
        "ci95_pct": 100 * 1.96 * float(np.sqrt(p * (1 - p) / n)) if n else float("nan"),
    }


def per_scenario(success: np.ndarray, scen: np.ndarray) -> dict[str, dict[str, float]]:
    out = {name: interval(success[scen == name]) for name in SCENARIOS if (scen == name).any()}
    out["total"] = interval(success)
    return out


def _tool_batch(rgb: np.ndarray, sil: np.ndarray) -> torch.Tensor:
    return (
        torch.cat([torch.from_numpy(rgb).permute(0, 3, 1, 2).float(), torch.from_numpy(sil)[:, None].float()], 1)
        / 255.0
    )


def _task_batch(img: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(img).permute(0, 3, 1, 2).float() / 255.0


@torch.no_grad()
def selection(model, a: dict[str, np.ndarray]) -> np.ndarray:  # noqa: ANN001
    """(N,) bool: the suitable kit tool scores highest."""
    zg = model.encode_task(_task_batch(a["task_image"]))
    scores = []
    for k in range(3):
        zt = model.encode_tool(_tool_batch(a["kit_rgb"][:, k], a["kit_sil"][:, k]))
        scores.append(model.success(zg, zt))
    return torch.stack(scores, 1).argmax(1).numpy() == a["kit_suitable"]


def warm_start_index(a: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) index of the first kit tool that is not the suitable one."""
    return np.where(a["kit_suitable"] == 0, 1, 0)


def imagination(model, a, tasks, cfg: ImagineConfig, batch: int, random_walk: bool, seed: int) -> dict:  # noqa: ANN001
    """Imagine from the warm starts; judge each decoded mesh with the trial."""
    n = len(tasks)
    start = warm_start_index(a)
    rows = np.arange(n)
    gen = torch.Generator().manual_seed(seed)
    ok, steps, sig = np.zeros(n, bool), np.zeros(n, int), np.zeros(n)
    t0 = time.perf_counter()
    faces = model.faces.numpy()
    for s in range(0, n, batch):
        idx = rows[s : s + batch]
        with torch.no_grad():
            zg = model.encode_task(_task_batch(a["task_image"][idx]))
            zt = model.encode_tool(_tool_batch(a["kit_rgb"][idx, start[idx]], a["kit_sil"][idx, start[idx]]))
        traj = imagine_latents(model, zg, zt, cfg, random_walk=random_walk, generator=gen)
        with torch.no_grad():
            verts = model.decode(traj.z).double().numpy()
        for j, i in enumerate(idx):
            ok[i] = check(Mesh(verts[j], faces), tasks[i]).success
        steps[idx], sig[idx] = traj.steps.numpy(), traj.success.numpy()
    return {"success": ok, "steps": steps, "sigma": sig, "wall_s": time.perf_counter() - t0}


def time_one(model, a, cfg: ImagineConfig, n: int) -> dict[str, float]:  # noqa: ANN001
    """Seconds of single imaginations (encode, optimise, decode) of the first n tasks, one thread."""
    start = warm_start_index(a)
    times, steps = [], []
    for i in range(min(n, len(start))):
        t0 = time.perf_counter()
        with torch.no_grad():
            zg = model.encode_task(_task_batch(a["task_image"][i : i + 1]))
            zt = model.encode_tool(_tool_batch(a["kit_rgb"][i : i + 1, start[i]], a["kit_sil"][i : i + 1, start[i]]))
        traj = imagine_latents(model, zg, zt, cfg)
        with torch.no_grad():
            model.decode(traj.z)
        times.append(time.perf_counter() - t0)
        steps.append(int(traj.steps[0]))
    if not times:
        return {}
    return {
        "tasks": len(times),
        "mean_s": float(np.mean(times)),
        "max_s": float(np.max(times)),
        "mean_steps": float(np.mean(steps)),
        "max_steps_taken": int(np.max(steps)),
    }


def select_instances(split, per_type: int) -> np.ndarray:  # noqa: ANN001
    scen = split.arrays["scenario"].astype(str)
    keep = np.concatenate([np.nonzero(scen == name)[0][:per_type] for name in SCENARIOS])
    return np.sort(keep)


def markdown(result: dict) -> str:
    names = [s for s in SCENARIOS if s in result["selection.task_driven"]] + ["total"]
    lines = [
        "# Tool synthesis: thesis Table 3.1 on held-out test tasks",
        "",
        f"Command: `{result['command']}`",
        "",
        f"Checkpoint `{result['checkpoint']}`; test split `{result['data']}` ({result['n_total']} tasks: "
        + ", ".join(f"{k} {v}" for k, v in result["n_per_scenario"].items())
        + f"). Imagination: {result['imagine']['optimizer']}, lr {result['imagine']['lr']}, at most "
        f"{result['imagine']['max_steps']} steps or sigma >= {result['imagine']['threshold']}; each imagined mesh is "
        "judged by the dataset's trial. Success in %, +- the 95 % interval (1.96 standard errors); the thesis's "
        "figures in brackets.",
        "",
        "| Scn | N | Selection task-unaware | Selection task-driven | Imagination random walk | "
        "Imagination task-unaware | Imagination task-driven |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in names:
        cells = []
        for row in ROWS:
            r = result[row][s]
            t = THESIS[row].get(s)
            ref = f" ({t[0]:.1f} +- {t[1]:.1f})" if t else ""
            cells.append(f"{r['success_pct']:.1f} +- {r['ci95_pct']:.1f}{ref}")
        lines.append(f"| {s} | {result['selection.task_driven'][s]['n']} | " + " | ".join(cells) + " |")
    tm = result.get("timing_one_imagination", {})
    if tm:
        lines += [
            "",
            f"One imagination (encode, optimise, decode; one instance, one thread), {tm['tasks']} tasks: "
            f"mean {tm['mean_s']:.2f} s, max {tm['max_s']:.2f} s ({tm['mean_steps']:.0f} steps on average).",
        ]
    im = result["imagination_detail"]
    lines += [
        "",
        "Steps and final sigma of the imaginations (mean over tasks):",
        "",
        "| method | mean steps | reached the threshold | mean final sigma | wall (s, batched) |",
        "|---|---|---|---|---|",
    ]
    for k, v in im.items():
        lines.append(
            f"| {k} | {v['mean_steps']:.0f} | {100 * v['reached']:.1f} % | {v['mean_sigma']:.3f} | {v['wall_s']:.0f} |"
        )
    lines += ["", f"Machine: {result['machine']}, torch threads {result['threads']}.", ""]
    return "\n".join(lines)


def morph_figure(model, a, tasks, cfg: ImagineConfig, path: Path, n: int = 5) -> None:  # noqa: ANN001
    """Imaginations of the first task of each scenario type: task image, then the tool along the morph."""
    from PIL import Image, ImageDraw

    from tool_synthesis.imagine import Imaginer
    from tool_synthesis.render import OrthoCamera, shaded_image

    imaginer = Imaginer(model_cfg_of(model), model, cfg)
    start = warm_start_index(a)
    scen = np.array([t.scenario for t in tasks])
    picks = [int(np.nonzero(scen == s)[0][0]) for s in SCENARIOS if (scen == s).any()][:n]
    cam = OrthoCamera(15.0, 60.0, (0.0, 0.5, 0.0), 0.7)
    rows = []
    for i in picks:
        res = imaginer.imagine(a["task_image"][i], (a["kit_rgb"][i, start[i]], a["kit_sil"][i, start[i]]))
        tiles = [np.asarray(Image.fromarray(a["task_image"][i]).resize((128, 128), Image.NEAREST))]
        for mesh, s, k in zip(res.morph, res.morph_success, res.morph_steps):
            rgb, _ = shaded_image(mesh.vertices, mesh.faces, cam, 128, (0.25, 0.45, 0.85))
            im = Image.fromarray(rgb)
            ImageDraw.Draw(im).text((3, 3), f"step {k}  sigma {s:.3f}", fill=(0, 0, 0))
            tiles.append(np.asarray(im))
        ok = check(res.mesh, tasks[i]).success
        im = Image.fromarray(np.concatenate(tiles, 1))
        ImageDraw.Draw(im).text((3, 116), f"{tasks[i].scenario}: trial {'passed' if ok else 'failed'}", fill=(0, 0, 0))
        rows.append(np.asarray(im))
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    Image.fromarray(np.concatenate(rows, 0)).save(path)


def model_cfg_of(model):  # noqa: ANN001, ANN201
    from tool_synthesis.config import ToolSynthConfig

    return ToolSynthConfig(model=model.cfg)


def run(args: argparse.Namespace) -> int:
    from tool_synthesis.dataset import generate_split
    from workcell.paths import repo_relative

    torch.set_num_threads(args.threads)
    cfg, models = load_model(args.checkpoint)
    for name in ("task_driven", "task_unaware"):
        if name not in models:
            raise DatasetError(f"the checkpoint has no {name} model: both setups are needed for Table 3.1")
    icfg = (
        cfg.imagine
        if args.max_steps is None
        else ImagineConfig(**{**cfg.imagine.__dict__, "max_steps": args.max_steps})
    )
    data = args.data
    if data is None:
        data = args.cache
        generate_split(data, "test", args.instances * len(SCENARIOS), progress=False)
    split = load_split(data, "test")
    if "kit_tools" not in split.arrays:
        raise DatasetError(
            f"{data}/test has no toolkits (kit_*): make it with `workcell dataset generate tools --split test`"
        )
    keep = select_instances(split, args.instances)
    a = {k: v[keep] for k, v in split.arrays.items()}
    tasks = [split.tasks()[i] for i in keep]
    scen = a["scenario"].astype(str)
    result: dict = {
        "command": "workcell bench tool_synthesis "
        + " ".join(sys.argv[3:] if sys.argv[1:3] == ["bench", "tool_synthesis"] else sys.argv[1:]),
        "checkpoint": repo_relative(args.checkpoint)
        if args.checkpoint
        else "shipped (share/tool_synthesis/models/tool_synthesis_cpu)",
        "data": repo_relative(data),
        "n_total": len(keep),
        "n_per_scenario": {s: int((scen == s).sum()) for s in SCENARIOS if (scen == s).any()},
        "imagine": icfg.__dict__,
        "threads": args.threads,
        "machine": f"{platform.processor() or platform.machine()} ({platform.node()})",
        "thesis": {k: {s: {"success_pct": v[0], "ci95_pct": v[1]} for s, v in d.items()} for k, d in THESIS.items()},
    }
    result["load_average"] = list(os.getloadavg())
    if args.timing_only:
        return _write_timing(result, time_one(models["task_driven"], a, icfg, max(1, args.timing_tasks)), args.out)
    for name in ("task_unaware", "task_driven"):
        result[f"selection.{name}"] = per_scenario(selection(models[name], a), scen)
        print(f"selection {name}: {result[f'selection.{name}']['total']['success_pct']:.1f} %", flush=True)
    detail = {}
    for key, model_name, rw in (
        ("random_walk", "task_driven", True),
        ("task_unaware", "task_unaware", False),
        ("task_driven", "task_driven", False),
    ):
        r = imagination(models[model_name], a, tasks, icfg, args.batch, rw, args.seed)
        result[f"imagination.{key}"] = per_scenario(r["success"], scen)
        detail[key] = {
            "mean_steps": float(r["steps"].mean()),
            "reached": float((r["sigma"] >= icfg.threshold).mean()),
            "mean_sigma": float(r["sigma"].mean()),
            "wall_s": r["wall_s"],
        }
        print(
            f"imagination {key}: {result[f'imagination.{key}']['total']['success_pct']:.1f} % ({r['wall_s']:.0f} s)",
            flush=True,
        )
    result["imagination_detail"] = detail
    if args.timing_tasks:
        result["timing_one_imagination"] = time_one(models["task_driven"], a, icfg, args.timing_tasks)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(_nested(result), indent=2, sort_keys=True) + "\n")
    out.with_suffix(".md").write_text(markdown(result))
    morph_figure(models["task_driven"], a, tasks, icfg, out.parent / f"{out.name}_morph.png")
    print(f"{out.with_suffix('.json')}, {out.with_suffix('.md')}")
    return 0


def _write_timing(result: dict, timing: dict, out: Path) -> int:
    """OUT.json and OUT.md of a --timing-only run."""
    result = {k: v for k, v in result.items() if k != "thesis"} | {"timing_one_imagination": timing}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    la = ", ".join(f"{x:.2f}" for x in result["load_average"])
    out.with_suffix(".md").write_text(
        "\n".join(
            [
                "# Tool synthesis: the time of one imagination",
                "",
                f"Command: `{result['command']}`",
                "",
                f"Checkpoint `{result['checkpoint']}`; the first {timing['tasks']} test tasks, one at a time, one torch "
                f"thread: encode, at most {result['imagine']['max_steps']} steps or sigma >= "
                f"{result['imagine']['threshold']}, decode.",
                "",
                "| tasks | mean s | max s | mean steps | most steps |",
                "|---|---|---|---|---|",
                f"| {timing['tasks']} | {timing['mean_s']:.2f} | {timing['max_s']:.2f} | {timing['mean_steps']:.0f} | "
                f"{timing['max_steps_taken']} |",
                "",
                f"Machine: {result['machine']}, load average at the start {la}.",
                "",
            ]
        )
    )
    print(f"{out.with_suffix('.json')}, {out.with_suffix('.md')}")
    return 0


def _nested(result: dict) -> dict:
    """'selection.task_driven' -> {'selection': {'task_driven': ...}} for the JSON file."""
    out: dict = {}
    for k, v in result.items():
        if k in ROWS:
            head, _, tail = k.partition(".")
            out.setdefault(head, {})[tail] = v
        else:
            out[k] = v
    return out
