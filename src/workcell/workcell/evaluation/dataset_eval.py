"""Score a perception pipeline on a dataset split with the thesis's metrics.

tabletop: the pipeline sees ONE view per scene (``view``, default 0, the front view), with
  ``reset()`` before every scene. Segmentation (ARI, ARI-FG, MSC, MSC-FG, background IoU) on
  that view; pose accuracy (symmetry-aware oriented-box IoU, Hungarian assignment, Table 6.3)
  over the objects visible in that view (>= ``min_visible_pixels`` mask pixels); reconstruction
  distance from the visible objects' full ground-truth surface points to the pipeline's object
  points (Table 6.1, FG only); per-frame time.
pairs: both scenes of a pair through the pipeline; each predicted object takes the identity of
  the ground-truth object its mask overlaps most (IoU > 0.5); latents matched across the two
  scenes (cosine and L2, one-to-one); accuracy over the objects of scene A (Table 6.2).
pushing / video3d: frames in order with ``reset()`` between videos; segmentation per frame
  (robot pixels form their own ground-truth segment in the full-image metrics, and are not
  foreground) and mask-based MOT over the objects (Tables 4.1, 4.2).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from workcell.datasets.loader import DatasetSplit, frame_from_sample, objects_from_sample, pair_side
from workcell.errors import DatasetError, InputError
from workcell.metrics import (
    Box3D,
    MOTEvaluator,
    match_boxes,
    match_objects,
    mean_scores,
    pose_accuracy,
    reconstruction_scores,
    segmentation_scores,
)
from workcell.metrics.tracking import mask_iou_matrix
from workcell.records import SceneEstimate

IOU_CURVE = np.round(np.linspace(0.05, 0.95, 19), 2)


@dataclass
class EvalOptions:
    """How a dataset is scored.

    view: the view a tabletop pipeline sees. min_visible_pixels: ground-truth objects with fewer
    mask pixels in that view are not scored for pose/reconstruction (they are counted).
    figures: number of scenes/videos drawn as PNG figures. progress: tqdm bar.
    """

    view: int = 0
    min_visible_pixels: int = 20
    figures: int = 4
    progress: bool = True


@dataclass
class EvalResult:
    """metrics: the summary written to metrics.json; per_item: one dict per scene/video;
    examples: what the figures need (input, GT, prediction) for the first scenes."""

    kind: str
    metrics: dict[str, Any]
    per_item: list[dict[str, Any]] = field(default_factory=list)
    examples: list[dict[str, Any]] = field(default_factory=list)
    ious: list[float] = field(default_factory=list)


def _boxes_gt(objects) -> tuple[list[Box3D], list[str]]:
    return [Box3D.from_pose(o.pose, o.size) for o in objects], [o.symmetry for o in objects]


def _boxes_pred(est: SceneEstimate) -> list[Box3D]:
    out = []
    for o in est.objects:
        if o.pose is not None and o.size is not None:
            out.append(Box3D.from_pose(o.pose, np.asarray(o.size, float)))
    return out


def _check_estimate(est: SceneEstimate, shape: tuple[int, int]) -> None:
    m = np.asarray(est.instance_mask)
    if m.shape != shape:
        raise InputError(f"pipeline returned an instance mask of shape {m.shape}, the input is {shape}")


def _bar(n: int, desc: str, on: bool):
    return tqdm(total=n, desc=desc, unit="scene", disable=not on)


def evaluate_tabletop(ds: DatasetSplit, pipeline, opts: EvalOptions) -> EvalResult:
    seg_rows, per, examples, ious = [], [], [], []
    rot_err, trans_err, recon_mean, recon_max, times = [], [], [], [], []
    skipped_invisible = 0
    n_objects = 0
    with _bar(len(ds), f"evaluate {ds.kind}/{ds.split}", opts.progress) as bar:
        for i, sample in enumerate(ds):
            if opts.view >= sample["rgb"].shape[0]:
                raise DatasetError(f"{sample['path']}: no view {opts.view}")
            frame = frame_from_sample(sample, opts.view)
            gt_mask = sample["mask"][opts.view]
            pipeline.reset()
            t0 = time.perf_counter()
            est = pipeline.process(frame)
            dt = time.perf_counter() - t0
            _check_estimate(est, gt_mask.shape)
            times.append(dt)
            seg = segmentation_scores(gt_mask, np.asarray(est.instance_mask)).as_dict()
            seg_rows.append(seg)
            objects = objects_from_sample(sample)
            visible = [k for k, o in enumerate(objects) if int((gt_mask == o.mask_id).sum()) >= opts.min_visible_pixels]
            skipped_invisible += len(objects) - len(visible)
            n_objects += len(visible)
            gt_boxes, syms = _boxes_gt([objects[k] for k in visible])
            matches = match_boxes(gt_boxes, _boxes_pred(est), syms)
            scene_ious = [m.iou for m in matches]
            ious += scene_ious
            rot_err += [m.rotation_error_rad for m in matches if m.pred_index is not None]
            trans_err += [m.translation_error_m for m in matches if m.pred_index is not None]
            row: dict[str, Any] = {
                "seed": int(sample["seed"]),
                "time_s": dt,
                "n_gt": len(visible),
                "n_pred": len(est.objects),
                **seg,
                "ious": scene_ious,
            }
            if visible:
                gt_pts = np.concatenate([sample["gt_points"][k] for k in visible]).astype(float)
                pts = [np.asarray(o.points, float) for o in est.objects if o.points is not None and len(o.points)]
                rec = reconstruction_scores(gt_pts, np.concatenate(pts) if pts else np.zeros((0, 3)))
                recon_mean.append(rec.gt_to_recon_mean_m)
                recon_max.append(rec.gt_to_recon_max_m)
                row.update(recon_mean_m=rec.gt_to_recon_mean_m, recon_max_m=rec.gt_to_recon_max_m)
            per.append(row)
            if i < opts.figures:
                examples.append(
                    {"sample": sample, "estimate": est, "view": opts.view, "matches": matches, "gt_boxes": gt_boxes}
                )
            bar.update(1)

    def stat(v: list[float]) -> dict[str, float]:
        a = np.asarray(v, float)
        a = a[np.isfinite(a)]
        if not len(a):
            return {"mean": float("nan"), "std": float("nan"), "median": float("nan"), "n": 0}
        return {"mean": float(a.mean()), "std": float(a.std()), "median": float(np.median(a)), "n": int(len(a))}

    acc = pose_accuracy(np.asarray(ious))
    metrics = {
        "segmentation": mean_scores(seg_rows),
        "pose": {
            **acc,
            "mean_iou": float(np.mean(ious)) if ious else float("nan"),
            "curve": {f"{t:g}": float(np.mean(np.asarray(ious) >= t)) if ious else float("nan") for t in IOU_CURVE},
            "rotation_error_deg": stat(list(np.rad2deg(rot_err))),
            "translation_error_m": stat(trans_err),
            "n_objects": n_objects,
            "n_objects_not_visible": skipped_invisible,
            "detected_fraction": float(len(trans_err) / n_objects) if n_objects else float("nan"),
        },
        "reconstruction": {
            "gt_to_recon_mean_m": stat(recon_mean),
            "gt_to_recon_max_m": stat(recon_max),
            "n_scenes_unreconstructed": int(np.sum(~np.isfinite(recon_mean))),
        },
        "time_s": stat(times),
    }
    return EvalResult("tabletop", metrics, per, examples, ious)


def _identities(est: SceneEstimate, gt_mask: np.ndarray, gt_ids: np.ndarray, gt_names) -> list[str | None]:
    """For each predicted object, the name of the GT object its mask overlaps with IoU > 0.5."""
    pm = np.asarray(est.instance_mask)
    P = [pm == o.mask_id for o in est.objects]
    G = [gt_mask == k for k in gt_ids]
    iou = mask_iou_matrix(G, P)
    out: list[str | None] = []
    for j in range(len(P)):
        i = int(np.argmax(iou[:, j])) if len(G) else -1
        out.append(str(gt_names[i]) if i >= 0 and iou[i, j] > 0.5 else None)
    return out


def evaluate_pairs(ds: DatasetSplit, pipeline, opts: EvalOptions) -> EvalResult:
    per, correct = [], {"cosine": 0, "l2": 0}
    n_objects = n_scored = 0
    with _bar(len(ds), f"evaluate {ds.kind}/{ds.split}", opts.progress) as bar:
        for sample in ds:
            sides = {}
            for side in ("a", "b"):
                s = pair_side(sample, side)
                pipeline.reset()
                est = pipeline.process(frame_from_sample(s, opts.view))
                ident = _identities(est, s["mask"][opts.view], s["mask_ids"], s["class_ids"])
                lat = [o.latent for o in est.objects]
                sides[side] = (ident, lat, s)
            ident_a, lat_a, sa = sides["a"]
            ident_b, lat_b, _ = sides["b"]
            n_objects += len(sa["class_ids"])
            ok_a = [j for j, n in enumerate(ident_a) if n is not None and lat_a[j] is not None]
            ok_b = [j for j, n in enumerate(ident_b) if n is not None and lat_b[j] is not None]
            row = {"seed": int(sample["seed"]), "n_objects": len(sa["class_ids"]), "scored": len(ok_a)}
            if ok_a and ok_b:
                A = np.stack([lat_a[j] for j in ok_a])
                B = np.stack([lat_b[j] for j in ok_b])
                for metric in ("cosine", "l2"):
                    assign = match_objects(A, B, metric)
                    hits = sum(1 for r, c in enumerate(assign) if c >= 0 and ident_b[ok_b[c]] == ident_a[ok_a[r]])
                    correct[metric] += hits
                    row[f"correct_{metric}"] = hits
            n_scored += len(ok_a)
            per.append(row)
            bar.update(1)
    metrics = {
        "matching": {
            f"accuracy_{m}_pct": 100.0 * correct[m] / n_objects if n_objects else float("nan") for m in correct
        }
        | {
            f"accuracy_{m}_of_identified_pct": 100.0 * correct[m] / n_scored if n_scored else float("nan")
            for m in correct
        }
        | {"n_objects": n_objects, "n_identified": n_scored}
    }
    return EvalResult("pairs", metrics, per)


def _video_labels(sample: dict, t: int, view: int) -> tuple[np.ndarray, np.ndarray]:
    mask, robot = sample["mask"][t], sample["robot_mask"][t]
    if mask.ndim == 3:
        mask, robot = mask[view], robot[view]
    return mask, robot


def evaluate_video(ds: DatasetSplit, pipeline, opts: EvalOptions) -> EvalResult:
    seg_rows, per, examples, times = [], [], [], []
    mot = MOTEvaluator()
    with _bar(len(ds), f"evaluate {ds.kind}/{ds.split}", opts.progress) as bar:
        for i, sample in enumerate(ds):
            pipeline.reset()
            mot.start_video()
            T = sample["rgb"].shape[0]
            preds = []
            for t in range(T):
                frame = frame_from_sample(sample, view=opts.view, t=t)
                gt_mask, robot = _video_labels(sample, t, opts.view)
                t0 = time.perf_counter()
                est = pipeline.process(frame)
                times.append(time.perf_counter() - t0)
                _check_estimate(est, gt_mask.shape)
                pm = np.asarray(est.instance_mask)
                full_gt = gt_mask.astype(np.int64).copy()
                full_gt[robot & (gt_mask == 0)] = int(gt_mask.max(initial=0)) + 1000  # the robot: its own segment
                seg = segmentation_scores(full_gt, pm).as_dict()
                fg = segmentation_scores(gt_mask, pm)  # FG metrics: the objects only, robot not foreground
                seg.update(ari_fg=fg.ari_fg, msc_fg=fg.msc_fg, msc_fg_weighted=fg.msc_fg_weighted)
                seg_rows.append(seg)
                gt_d = {int(k): gt_mask == k for k in np.unique(gt_mask) if k != 0}
                pred_d = {o.id: pm == o.mask_id for o in est.objects}
                mot.add_frame(gt_d, pred_d)
                preds.append(pm)
            per.append({"seed": int(sample["seed"]), "frames": T})
            if i < opts.figures:
                examples.append({"sample": sample, "pred_masks": np.stack(preds), "view": opts.view})
            bar.update(1)
    a = np.asarray(times)
    metrics = {
        "segmentation": mean_scores(seg_rows),
        "tracking": mot.summary().as_dict(),
        "time_s": {"mean": float(a.mean()) if len(a) else float("nan"), "n": int(len(a))},
    }
    return EvalResult(ds.kind, metrics, per, examples)


EVALUATORS: dict[str, Callable[[DatasetSplit, Any, EvalOptions], EvalResult]] = {
    "tabletop": evaluate_tabletop,
    "pairs": evaluate_pairs,
    "pushing": evaluate_video,
    "video3d": evaluate_video,
}
