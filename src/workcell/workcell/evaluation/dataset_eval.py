"""Score a perception pipeline on a dataset split with the thesis's metrics.

tabletop: the pipeline sees ONE view per scene (``view``, default 0, the front view), with
  ``reset()`` before every scene. Segmentation (ARI, ARI-FG, MSC, MSC-FG, background IoU) on
  that view; pose accuracy (symmetry-aware oriented-box IoU, Hungarian assignment, Table 6.3)
  over the objects visible in that view (>= ``min_visible_pixels`` mask pixels), for the pipeline's
  own boxes and, where ``EvalOptions.box_variants`` names other pipelines (the thesis's box rule of
  the same model), for theirs; reconstruction distance from the visible objects' full ground-truth
  surface points to the pipeline's object points, the model's own predicted surface (Table 6.1,
  FG only), and, where the pipeline also returns its observed points
  (``extras["observed_points"]``), to the union of both as a separate figure; per-frame time.
pairs: both scenes of a pair through the pipeline; every detection takes part in the one-to-one
  latent matching (cosine and L2); a detection takes the identity of the ground-truth object its
  mask overlaps with IoU > 0.5, or none; an object of scene A counts as matched only when its
  detection is assigned to the detection of the same object in scene B, so a missed object, a
  detection of no object and a wrong assignment all count against the accuracy (Table 6.2).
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
    box_variants: dict[str, Any] = field(default_factory=dict)  # name -> pipeline whose boxes are also scored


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


def _stat(v: list[float]) -> dict[str, float]:
    a = np.asarray(v, float)
    a = a[np.isfinite(a)]
    if not len(a):
        return {"mean": float("nan"), "std": float("nan"), "median": float("nan"), "n": 0}
    return {"mean": float(a.mean()), "std": float(a.std()), "median": float(np.median(a)), "n": int(len(a))}


@dataclass
class _PoseScores:
    """Box matches of one box source over a split."""

    ious: list[float] = field(default_factory=list)
    rot_err: list[float] = field(default_factory=list)
    trans_err: list[float] = field(default_factory=list)

    def add(self, gt_boxes: list[Box3D], syms: list[str], est: SceneEstimate) -> list:
        matches = match_boxes(gt_boxes, _boxes_pred(est), syms)
        self.ious += [m.iou for m in matches]
        self.rot_err += [m.rotation_error_rad for m in matches if m.pred_index is not None]
        self.trans_err += [m.translation_error_m for m in matches if m.pred_index is not None]
        return matches

    def summary(self, n_objects: int) -> dict[str, Any]:
        ious = np.asarray(self.ious)
        return {
            **pose_accuracy(ious),
            "mean_iou": float(ious.mean()) if len(ious) else float("nan"),
            "curve": {f"{t:g}": float(np.mean(ious >= t)) if len(ious) else float("nan") for t in IOU_CURVE},
            "rotation_error_deg": _stat(list(np.rad2deg(self.rot_err))),
            "translation_error_m": _stat(self.trans_err),
            "detected_fraction": float(len(self.trans_err) / n_objects) if n_objects else float("nan"),
        }


def evaluate_tabletop(ds: DatasetSplit, pipeline, opts: EvalOptions) -> EvalResult:
    seg_rows, per, examples = [], [], []
    pose = _PoseScores()
    variants = {name: _PoseScores() for name in opts.box_variants}
    recon_mean, recon_max, merged_mean, merged_max, times = [], [], [], [], []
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
            matches = pose.add(gt_boxes, syms, est)
            for name, other in opts.box_variants.items():
                other.reset()
                alt = other.process(frame)
                _check_estimate(alt, gt_mask.shape)
                variants[name].add(gt_boxes, syms, alt)
            row: dict[str, Any] = {
                "seed": int(sample["seed"]),
                "time_s": dt,
                "n_gt": len(visible),
                "n_pred": len(est.objects),
                **seg,
                "ious": [m.iou for m in matches],
            }
            if visible:
                gt_pts = np.concatenate([sample["gt_points"][k] for k in visible]).astype(float)
                pts = [np.asarray(o.points, float) for o in est.objects if o.points is not None and len(o.points)]
                own = np.concatenate(pts) if pts else np.zeros((0, 3))
                rec = reconstruction_scores(gt_pts, own)
                recon_mean.append(rec.gt_to_recon_mean_m)
                recon_max.append(rec.gt_to_recon_max_m)
                row.update(recon_mean_m=rec.gt_to_recon_mean_m, recon_max_m=rec.gt_to_recon_max_m)
                observed = est.extras.get("observed_points")
                if observed is not None:
                    merged = reconstruction_scores(gt_pts, np.concatenate([own, np.asarray(observed, float)]))
                    merged_mean.append(merged.gt_to_recon_mean_m)
                    merged_max.append(merged.gt_to_recon_max_m)
            per.append(row)
            if i < opts.figures:
                examples.append(
                    {"sample": sample, "estimate": est, "view": opts.view, "matches": matches, "gt_boxes": gt_boxes}
                )
            bar.update(1)

    metrics = {
        "segmentation": mean_scores(seg_rows),
        "pose": {
            **pose.summary(n_objects),
            "n_objects": n_objects,
            "n_objects_not_visible": skipped_invisible,
            **{name: v.summary(n_objects) for name, v in variants.items()},
        },
        "reconstruction": {
            "gt_to_recon_mean_m": _stat(recon_mean),
            "gt_to_recon_max_m": _stat(recon_max),
            "n_scenes_unreconstructed": int(np.sum(~np.isfinite(recon_mean))),
        },
        "time_s": _stat(times),
    }
    if merged_mean:
        metrics["reconstruction"]["with_observed_points"] = {
            "gt_to_recon_mean_m": _stat(merged_mean),
            "gt_to_recon_max_m": _stat(merged_max),
        }
    return EvalResult("tabletop", metrics, per, examples, pose.ious)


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
    n_objects = n_detections = n_unmatched = 0
    with _bar(len(ds), f"evaluate {ds.kind}/{ds.split}", opts.progress) as bar:
        for sample in ds:
            sides = {}
            for side in ("a", "b"):
                s = pair_side(sample, side)
                pipeline.reset()
                est = pipeline.process(frame_from_sample(s, opts.view))
                ident = _identities(est, s["mask"][opts.view], s["mask_ids"], s["class_ids"])
                n_detections += len(ident)
                n_unmatched += sum(1 for n in ident if n is None)
                lat = [o.latent for o in est.objects]
                sides[side] = (ident, lat, s)
            ident_a, lat_a, sa = sides["a"]
            ident_b, lat_b, _ = sides["b"]
            n_objects += len(sa["class_ids"])
            # every detection with a latent takes part; identities only decide what counts as correct
            use_a = [j for j in range(len(ident_a)) if lat_a[j] is not None]
            use_b = [j for j in range(len(ident_b)) if lat_b[j] is not None]
            row = {
                "seed": int(sample["seed"]),
                "n_objects": len(sa["class_ids"]),
                "n_detections_a": len(ident_a),
                "n_detections_b": len(ident_b),
            }
            if use_a and use_b:
                A = np.stack([lat_a[j] for j in use_a])
                B = np.stack([lat_b[j] for j in use_b])
                for metric in ("cosine", "l2"):
                    assign = match_objects(A, B, metric)
                    hits = sum(
                        1
                        for r, c in enumerate(assign)
                        if c >= 0 and ident_a[use_a[r]] is not None and ident_b[use_b[c]] == ident_a[use_a[r]]
                    )
                    correct[metric] += hits
                    row[f"correct_{metric}"] = hits
            per.append(row)
            bar.update(1)
    metrics = {
        "matching": {
            f"accuracy_{m}_pct": 100.0 * correct[m] / n_objects if n_objects else float("nan") for m in correct
        }
        | {"n_objects": n_objects, "n_detections": n_detections, "unmatched_detections": n_unmatched}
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
    "clutter": evaluate_tabletop,  # the tabletop format at 640x480
    "pairs": evaluate_pairs,
    "pushing": evaluate_video,
    "video3d": evaluate_video,
}
