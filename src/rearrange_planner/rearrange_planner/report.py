"""Demo report: before / goal / after images with masks (PNG) and a Markdown summary.

Pure numpy + Pillow + matplotlib (Agg); no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

PALETTE = np.array([
    [230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180],
    [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212], [0, 128, 128], [170, 110, 40],
], dtype=np.uint8)


@dataclass
class ObjectRow:
    """One line of the per-object table (ground truth)."""

    name: str
    goal_xy: np.ndarray
    final_xy: np.ndarray
    distance_m: float
    yaw_error_deg: float
    on_table: bool
    success: bool


def overlay(rgb: np.ndarray, mask: np.ndarray | None, alpha: float = 0.55) -> np.ndarray:
    """Colour each label of ``mask`` over ``rgb`` (label 0 left as is)."""
    out = rgb.astype(np.float32).copy()
    if mask is None or mask.shape != rgb.shape[:2]:
        return rgb
    for k in np.unique(mask):
        if k == 0:
            continue
        sel = mask == k
        out[sel] = (1 - alpha) * out[sel] + alpha * PALETTE[(int(k) - 1) % len(PALETTE)]
    return np.clip(out, 0, 255).astype(np.uint8)


def _save(img: np.ndarray, path: Path) -> None:
    from PIL import Image

    Image.fromarray(img).save(path)


def write_report(out: Path, stages: dict[str, dict], rows: list[ObjectRow], meta: dict, log_lines: list[str]) -> Path:
    """Write PNGs of each stage (colour, perception mask overlay, ground-truth mask overlay), an
    overview figure, and report.md. stages: name -> {"rgb", "mask" (perception, or None), "gt_mask"}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    names = list(stages)
    fig, axes = plt.subplots(3, len(names), figsize=(4.2 * len(names), 9.6), squeeze=False)
    for c, st in enumerate(names):
        s = stages[st]
        imgs = {"color": s["rgb"], "perception": overlay(s["rgb"], s.get("mask")),
                "ground_truth": overlay(s["rgb"], s.get("gt_mask"))}
        for r, (kind, img) in enumerate(imgs.items()):
            _save(img, out / f"{st}_{kind}.png")
            ax = axes[r][c]
            ax.imshow(img)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(st, fontsize=13)
            if c == 0:
                ax.set_ylabel({"color": "camera", "perception": f"{meta.get('perception', '')} masks",
                               "ground_truth": "ground-truth masks"}[kind], fontsize=11)
    fig.tight_layout()
    fig.savefig(out / "overview.png", dpi=80)
    plt.close(fig)
    n_ok = sum(r.success for r in rows)
    mean = float(np.mean([r.distance_m for r in rows])) if rows else math.nan
    lines = [
        "# Rearrangement demo",
        "",
        f"- perception: **{meta.get('perception')}**; objects: {', '.join(r.name for r in rows)}",
        f"- goal layout seed {meta.get('goal_seed')}, start layout seed {meta.get('start_seed')} (held-out test seeds)",
        f"- planner result: **{meta.get('status')}** ({meta.get('message')}), {meta.get('steps')} pick-and-place attempts",
        f"- placed within tolerance ({meta.get('tol_cm')} cm, {meta.get('tol_deg')} deg): {n_ok} of {len(rows)}; "
        f"mean final distance to goal {mean:.3f} m (thesis Table 4.4 metric)",
        f"- bag: `{meta.get('bag')}`",
        f"- wall time: {meta.get('wall_s', 0):.0f} s",
        "",
        "![overview](overview.png)",
        "",
        "Columns: the goal scene (captured as the goal image), the shuffled start, the end. Rows: camera image,",
        "the planner's perception (instance masks), the simulator's ground-truth masks.",
        "",
        "| object | goal x, y (m) | final x, y (m) | distance to goal (m) | yaw error (deg) | on table | success |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r.name} | {r.goal_xy[0]:+.3f}, {r.goal_xy[1]:+.3f} | {r.final_xy[0]:+.3f}, {r.final_xy[1]:+.3f} | "
                     f"{r.distance_m:.3f} | {r.yaw_error_deg:.1f} | {'yes' if r.on_table else 'NO'} | "
                     f"{'yes' if r.success else 'no'} |")
    lines += ["", "## What the planner did", "", "```", *log_lines, "```", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def format_table(rows: list[ObjectRow]) -> str:
    """The per-object table as plain text for the terminal."""
    head = f"{'object':<18}{'distance to goal':>18}{'yaw error':>12}{'on table':>10}{'success':>9}"
    out = [head, "-" * len(head)]
    for r in rows:
        out.append(f"{r.name:<18}{r.distance_m * 100:>15.1f} cm{r.yaw_error_deg:>8.1f} deg{('yes' if r.on_table else 'NO'):>10}"
                   f"{('yes' if r.success else 'no'):>9}")
    return "\n".join(out)
