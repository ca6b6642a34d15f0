"""Imagine a tool for a task image: writes the mesh (.obj, .ply), the morph as a PNG strip, and result.json.

    workcell imagine TASK_IMAGE -o DIR [--checkpoint model.pt] [--setup task_driven] [--max-steps N]
                     [--start-tool TOOL.png --start-silhouette SIL.png]

TASK_IMAGE: an RGB PNG of the model's task size (64 x 64 for the shipped model), drawn as the dataset
draws it (white table, red boundary, blue obstacles, green target). Without --start-tool the imagination
starts from a short thin stick.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from workcell.errors import InputError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task_image", type=Path, help="RGB PNG of the task (the model's task size)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output directory")
    p.add_argument("--checkpoint", type=Path, default=None, help="model.pt (default: the shipped model)")
    p.add_argument("--setup", default="task_driven", choices=("task_driven", "task_unaware"))
    p.add_argument("--max-steps", type=int, default=None, help="steps at most (default: the model's, 10,000)")
    p.add_argument("--start-tool", type=Path, default=None, help="RGB PNG of the start tool (with --start-silhouette)")
    p.add_argument("--start-silhouette", type=Path, default=None, help="grey PNG of the start tool's silhouette")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")


def read_png(path: Path, mode: str) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            if mode == "RGB" and im.mode not in ("RGB", "RGBA"):
                raise InputError(f"{path}: expected an RGB image, got mode {im.mode}")
            return np.asarray(im.convert(mode))
    except (OSError, UnidentifiedImageError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise InputError(f"{path}: no such file") from exc
        raise InputError(f"{path} is not a readable image: {exc}") from exc


def morph_strip(result, task_image: np.ndarray, size: int = 128) -> np.ndarray:  # noqa: ANN001
    """The task image, then the tool at each morph frame (3D view), labelled with step and sigma."""
    from PIL import Image, ImageDraw

    from tool_synthesis.render import OrthoCamera, shaded_image

    cam = OrthoCamera(15.0, 60.0, (0.0, 0.5, 0.0), 0.7)
    tiles = [np.asarray(Image.fromarray(task_image).resize((size, size), Image.NEAREST))]
    for mesh, s, k in zip(result.morph, result.morph_success, result.morph_steps):
        rgb, _ = shaded_image(mesh.vertices, mesh.faces, cam, size, (0.25, 0.45, 0.85))
        im = Image.fromarray(rgb)
        ImageDraw.Draw(im).text((3, 3), f"step {k}\nsigma {s:.3f}", fill=(0, 0, 0))
        tiles.append(np.asarray(im))
    return np.concatenate(tiles, 1)


def run(args: argparse.Namespace) -> int:
    import torch
    import trimesh
    from PIL import Image

    from tool_synthesis.config import ImagineConfig
    from tool_synthesis.imagine import Imaginer

    torch.set_num_threads(args.threads)
    if (args.start_tool is None) != (args.start_silhouette is None):
        raise InputError("--start-tool and --start-silhouette go together")
    task = read_png(args.task_image, "RGB")
    start = None
    if args.start_tool is not None:
        start = (read_png(args.start_tool, "RGB"), read_png(args.start_silhouette, "L"))
    imaginer = Imaginer.from_checkpoint(args.checkpoint, args.setup)
    if args.max_steps is not None:
        imaginer.imagine_cfg = ImagineConfig(**{**imaginer.imagine_cfg.__dict__, "max_steps": args.max_steps})
    result = imaginer.imagine(task, start)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mesh = trimesh.Trimesh(result.mesh.vertices, result.mesh.faces, process=False)
    mesh.export(out / "tool.obj")
    mesh.export(out / "tool.ply")
    Image.fromarray(morph_strip(result, task)).save(out / "morph.png")
    summary = {
        "task_image": str(args.task_image),
        "setup": args.setup,
        "success_estimate": result.success_estimate,
        "reached_threshold": result.success_estimate >= imaginer.imagine_cfg.threshold,
        "steps": result.steps,
        "morph_steps": result.morph_steps,
        "morph_success": result.morph_success,
        "watertight": bool(mesh.is_watertight),
    }
    (out / "result.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(
        f"{out}/tool.obj, tool.ply, morph.png: success estimate {result.success_estimate:.4f} after {result.steps} steps"
    )
    return 0
