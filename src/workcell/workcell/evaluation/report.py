"""Write an evaluation: metrics.json, report.md (the thesis's tables beside ours) and PNG figures."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from workcell.datasets.format import write_json_atomic  # noqa: E402
from workcell.evaluation import thesis  # noqa: E402
from workcell.evaluation.dataset_eval import EvalResult  # noqa: E402
from workcell.metrics.boxes import _EDGES  # noqa: E402

PALETTE = np.array(
    [
        [0, 0, 0],
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
        [0, 128, 128],
        [220, 190, 255],
    ],
    dtype=np.uint8,
)


def overlay(rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.55) -> np.ndarray:
    """rgb (H, W, 3) with each non-zero label painted in a palette colour."""
    lab = np.asarray(labels).astype(np.int64)
    colour = PALETTE[1:][(lab - 1) % (len(PALETTE) - 1)]
    out = rgb.astype(np.float32).copy()
    m = lab > 0
    out[m] = (1 - alpha) * out[m] + alpha * colour[m]
    return out.clip(0, 255).astype(np.uint8)


def _project(K: np.ndarray, T_world_camera: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    Tc = np.linalg.inv(T_world_camera)
    pc = P @ Tc[:3, :3].T + Tc[:3, 3]
    z = pc[:, 2]
    uv = pc[:, :2] / np.maximum(z[:, None], 1e-6) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    return uv, z > 1e-3


def draw_boxes(ax, K, T, boxes, colour: str, lw: float = 1.2) -> None:
    for b in boxes:
        uv, ok = _project(K, T, b.corners())
        for a, c in _EDGES:
            if ok[a] and ok[c]:
                ax.plot([uv[a, 0], uv[c, 0]], [uv[a, 1], uv[c, 1]], color=colour, lw=lw)


def tabletop_figure(result: EvalResult, path: Path, name: str) -> None:
    from workcell.evaluation.dataset_eval import _boxes_pred

    ex = result.examples
    if not ex:
        return
    fig, axes = plt.subplots(len(ex), 4, figsize=(12, 3.1 * len(ex)), squeeze=False)
    for r, e in enumerate(ex):
        s, est, v = e["sample"], e["estimate"], e["view"]
        rgb, K, T = s["rgb"][v], s["K"][v], s["T_world_camera"][v]
        H, W = rgb.shape[:2]
        panels = [
            (rgb, f"input (seed {s['seed']}, view {v})"),
            (overlay(rgb, s["mask"][v]), "ground-truth masks"),
            (overlay(rgb, est.instance_mask), f"{name}: masks ({len(est.objects)} objects)"),
            (rgb, "boxes: ground truth (green), predicted (red)"),
        ]
        for c, (img, title) in enumerate(panels):
            ax = axes[r, c]
            ax.imshow(img)
            ax.set_title(title, fontsize=8)
            ax.set_xlim(-0.5, W - 0.5)
            ax.set_ylim(H - 0.5, -0.5)
            ax.axis("off")
        draw_boxes(axes[r, 3], K, T, e["gt_boxes"], "lime")
        draw_boxes(axes[r, 3], K, T, _boxes_pred(est), "red")
        ious = [m.iou for m in e["matches"]]
        axes[r, 3].set_title(f"boxes: GT (green), pred (red); IoU {', '.join(f'{x:.2f}' for x in ious)}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def pose_curve_figure(result: EvalResult, path: Path, name: str) -> None:
    ious = np.asarray(result.ious)
    if not len(ious):
        return
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ts = np.linspace(0, 1, 101)
    ax.plot(ts, [(ious >= t).mean() for t in ts], label=f"{name} (ours, n={len(ious)})", color="black")
    t63 = thesis.TABLE_6_3
    for row, style in (("DreamUp3D (SC only)", "o"), ("ObPose (obs. pclds only)", "s")):
        xs = [0.3, 0.5, 0.7]
        ys = [t63.rows[row][f"acc@{x:g}"][0] for x in xs]
        ax.plot(xs, ys, style + "--", label=f"{row} (thesis Table 6.3)")
    ax.set_xlabel("3D IoU threshold")
    ax.set_ylabel("fraction of objects with IoU >= threshold")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def video_figure(result: EvalResult, path: Path, name: str) -> None:
    ex = result.examples
    if not ex:
        return
    T = ex[0]["sample"]["rgb"].shape[0]
    ts = sorted(set(np.linspace(0, T - 1, min(T, 5)).round().astype(int).tolist()))
    fig, axes = plt.subplots(2 * len(ex), len(ts), figsize=(2.2 * len(ts), 4.4 * len(ex)), squeeze=False)
    for r, e in enumerate(ex):
        s, v = e["sample"], e["view"]
        for c, t in enumerate(ts):
            rgb, gt = s["rgb"][t], s["mask"][t]
            if rgb.ndim == 4:
                rgb, gt = rgb[v], gt[v]
            for k, (lab, what) in enumerate(((gt, "GT"), (e["pred_masks"][t], name))):
                ax = axes[2 * r + k, c]
                ax.imshow(overlay(rgb, lab))
                ax.set_title(f"seed {s['seed']} t={t} {what}", fontsize=7)
                ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _m(d: dict, key: str) -> tuple[float, float | None]:
    v = d.get(key, {})
    if isinstance(v, dict):
        return v.get("mean", float("nan")), v.get("std")
    return float(v), None


def _clean(o: Any) -> Any:
    """JSON-safe copy: NaN/inf -> None."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_clean(v) for v in o]
    if isinstance(o, float | np.floating):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def write_report(result: EvalResult, out: Path, info: dict[str, Any]) -> dict[str, Path]:
    """Write metrics.json, report.md and figures into ``out``; returns the paths written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    name = info["pipeline"]
    figs: dict[str, Path] = {}
    if result.kind == "tabletop":
        figs["examples"] = out / "examples.png"
        tabletop_figure(result, figs["examples"], name)
        figs["pose_curve"] = out / "pose_accuracy_vs_iou.png"
        pose_curve_figure(result, figs["pose_curve"], name)
    elif result.kind in ("pushing", "video3d"):
        figs["examples"] = out / "tracking_examples.png"
        video_figure(result, figs["examples"], name)
    figs = {k: p for k, p in figs.items() if p.exists()}
    doc = {
        **info,
        "kind": result.kind,
        "metrics": result.metrics,
        "per_item": result.per_item,
        "figures": {k: p.name for k, p in figs.items()},
    }
    write_json_atomic(out / "metrics.json", _clean(doc))
    (out / "report.md").write_text(markdown_report(result, info, figs))
    return {"metrics": out / "metrics.json", "report": out / "report.md", **figs}


def markdown_report(result: EvalResult, info: dict[str, Any], figs: dict[str, Path]) -> str:
    name = info["pipeline"]
    m = result.metrics
    L = [
        f"# Evaluation: `{name}` on {info['target']} ({info.get('split', '')})",
        "",
        f"- command: `{info['command']}`",
        f"- scored: {info['n_items']} {'videos' if result.kind in ('pushing', 'video3d') else 'scenes'}"
        f" of kind `{info.get('dataset_kind', result.kind)}`; generated {info['date_utc']} on {info.get('host', '?')}",
        "- thesis rows are the thesis's own figures on its own data; ours are measured by this command on "
        "our simulated data and are comparable in kind, not in data.",
        "- "
        + (
            "held-out data: the test split (seeds disjoint from training)."
            if info.get("split") in ("test", "bag")
            else f"**split `{info.get('split')}` is not the test split: development figures, not results.**"
        ),
        "",
    ]
    if result.kind == "tabletop":
        p = m["pose"]
        L += [
            "## Pose estimation (thesis Table 6.3)",
            "",
            thesis.markdown(
                thesis.TABLE_6_3,
                {
                    label: {k: (q[k], None) for k in ("acc@0.3", "acc@0.5", "acc@0.7")}
                    for label, q in [(name, p)]
                    + ([(f"{name}, thesis box", p["thesis_box"])] if "thesis_box" in p else [])
                },
            ),
            "",
            f"Ours: {p['n_objects']} objects visible in the input view ({p['n_objects_not_visible']} not visible, "
            f"not scored); detected (assigned an overlapping box): {p['detected_fraction']:.2f}; mean IoU "
            f"{p['mean_iou']:.3f}; rotation error (symmetry-aware, box axes relabelled) median "
            f"{p['rotation_error_deg']['median']:.1f} deg; centre error median "
            f"{100 * p['translation_error_m']['median']:.1f} cm.",
            "",
        ]
        if "thesis_box" in p:
            q = p["thesis_box"]
            L += [
                "The thesis box is the minimum-volume box of all the object's points (observed and completed), "
                f"with no footprint rule: mean IoU {q['mean_iou']:.3f}, rotation error median "
                f"{q['rotation_error_deg']['median']:.1f} deg, centre error median "
                f"{100 * q['translation_error_m']['median']:.1f} cm.",
                "",
            ]
        s = m["segmentation"]
        L += [
            "## Segmentation (thesis Table 5.2, YCB static)",
            "",
            thesis.markdown(thesis.TABLE_5_2, {name: {k: _m(s, k) for k in ("bg_iou", "ari_fg", "msc_fg")}}),
            "",
            f"Ours, full-image: ARI {_fmt(s, 'ari')}, MSC {_fmt(s, 'msc')}.",
            "",
        ]
        r = m["reconstruction"]
        L += [
            "## Reconstruction (thesis Table 6.1)",
            "",
            thesis.markdown(
                thesis.TABLE_6_1,
                {f"{name} (FG only)": {"gt_to_recon_mean_m": _m(r, "gt_to_recon_mean_m"), "time_s": _m(m, "time_s")}},
                digits=4,
            ),
            "",
            "Our figure is the distance to the model's own predicted surface (the occupied voxels of each "
            f"object's radiance field); max distance (the directed Hausdorff distance proper) "
            f"{_fmt(r, 'gt_to_recon_max_m', 4)} m.",
            "",
        ]
        if "with_observed_points" in r:
            w = r["with_observed_points"]
            L += [
                "With the observed points added to the predicted surface (the product's merged cloud, a separate "
                f"figure): mean {_fmt(w, 'gt_to_recon_mean_m', 4)} m, max {_fmt(w, 'gt_to_recon_max_m', 4)} m.",
                "",
            ]
    elif result.kind == "pairs":
        mt = m["matching"]
        L += [
            "## Object matching (thesis Table 6.2)",
            "",
            thesis.markdown(
                thesis.TABLE_6_2,
                {
                    f"{name} (cosine)": {"accuracy_pct": (mt["accuracy_cosine_pct"], None)},
                    f"{name} (L2)": {"accuracy_pct": (mt["accuracy_l2_pct"], None)},
                },
                digits=1,
            ),
            "",
            f"Ours: {mt['n_objects']} objects in scene A; {mt['n_detections']} detections in both scenes, "
            f"{mt['unmatched_detections']} of them of no object (mask IoU <= 0.5 with every object). Every "
            "detection takes part in the matching; an object not detected, or assigned to a detection of "
            "another object or of no object, counts as a miss.",
            "",
        ]
    else:
        s, tr = m["segmentation"], m["tracking"]
        L += [
            "## Segmentation (thesis Table 4.1)",
            "",
            thesis.markdown(thesis.TABLE_4_1, {name: {k: _m(s, k) for k in ("ari_fg", "msc_fg", "ari", "msc")}}),
            "",
            "## Tracking (thesis Table 4.2)",
            "",
            thesis.markdown(thesis.TABLE_4_2, {name: {k: (tr[k], None) for k in thesis.TABLE_4_2.columns}}, digits=1),
            "",
            f"Ours: {tr['num_unique_objects']} objects, {tr['num_objects']} object occurrences over "
            f"{tr['num_frames']} frames.",
            "",
        ]
    if figs:
        L += ["## Figures", ""] + [f"![{k}]({p.name})" for k, p in figs.items()] + [""]
    L += [
        "## How these are computed",
        "",
        "See docs/evaluation.md: ARI/MSC as the reference code (sklearn ARI on argmax labels; MSC = mean "
        "best IoU per ground-truth segment), MOT with motmetrics (distance 1 - mask IoU, match needs IoU > 0.5, "
        "masks <= 5 px dropped), exact oriented-box IoU, GT-to-reconstruction mean distance (the thesis's DHD).",
        "",
    ]
    return "\n".join(L)


def _fmt(d: dict, key: str, digits: int = 3) -> str:
    mean, std = _m(d, key)
    return f"{mean:.{digits}f}" + (f" +- {std:.{digits}f}" if std is not None else "")


def now_utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def load_metrics(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())
