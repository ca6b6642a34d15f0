"""Image segmentation metrics as the thesis (ch. 4 and 5) and its reference code compute them.

- ARI / ARI-FG: ``sklearn.metrics.adjusted_rand_score`` on argmax labels; the FG variant keeps only
  the pixels whose ground truth is a foreground object (label > 0).
- MSC / MSC-FG (mean segmentation covering): for each ground-truth segment, the best IoU over the
  predicted segments, averaged without weights; the FG variant iterates over foreground ground-truth
  segments only (predicted segments, background included, are all candidates, IoU over all pixels),
  as GENESIS-v2's ``average_segcover(..., ignore_background=True)`` does. The pixel-weighted variant
  is returned beside it.
- Background mIoU: IoU of the predicted background (label 0) with the ground-truth background.

Inputs are label images (H, W) of non-negative integers, 0 = background, or soft masks (K, H, W),
which are turned into labels by argmax over K (component 0 = background).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from sklearn.metrics import adjusted_rand_score

from workcell.errors import InputError


def to_labels(x: np.ndarray) -> np.ndarray:
    """(H, W) integer labels, or (K, H, W) soft masks -> (H, W) argmax labels (int64)."""
    a = np.asarray(x)
    if a.ndim == 3 and np.issubdtype(a.dtype, np.floating):
        return np.argmax(a, axis=0).astype(np.int64)
    if a.ndim != 2:
        raise InputError(f"segmentation must be (H, W) labels or (K, H, W) soft masks, got shape {a.shape}")
    if np.issubdtype(a.dtype, np.floating):
        raise InputError("(H, W) segmentation must hold integer labels, got floats")
    if a.size and a.min() < 0:
        raise InputError("segmentation labels must be non-negative")
    return a.astype(np.int64)


def _pair(gt: np.ndarray, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    g, p = to_labels(gt), to_labels(pred)
    if g.shape != p.shape:
        raise InputError(f"ground truth {g.shape} and prediction {p.shape} differ in shape")
    return g, p


def ari(gt: np.ndarray, pred: np.ndarray) -> float:
    """Adjusted Rand index over all pixels (background counts as a segment)."""
    g, p = _pair(gt, pred)
    return float(adjusted_rand_score(g.ravel(), p.ravel()))


def ari_fg(gt: np.ndarray, pred: np.ndarray) -> float:
    """ARI over the pixels whose ground truth is a foreground object; NaN if there are none."""
    g, p = _pair(gt, pred)
    fg = g > 0
    if not fg.any():
        return float("nan")
    return float(adjusted_rand_score(g[fg], p[fg]))


def _iou_table(g: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labels of g, labels of p and their (len(g_labels), len(p_labels)) IoU table (one pass)."""
    gl, gi = np.unique(g.ravel(), return_inverse=True)
    pl, pi = np.unique(p.ravel(), return_inverse=True)
    inter = np.zeros((len(gl), len(pl)), dtype=np.int64)
    np.add.at(inter, (gi, pi), 1)
    area_g = inter.sum(1, keepdims=True)
    area_p = inter.sum(0, keepdims=True)
    union = area_g + area_p - inter
    return gl, pl, inter / np.maximum(union, 1)


def msc(gt: np.ndarray, pred: np.ndarray, foreground_only: bool = False, weighted: bool = False) -> float:
    """Mean segmentation covering of the ground truth by the prediction.

    foreground_only: iterate over foreground ground-truth segments only (MSC-FG).
    weighted: weight each segment's best IoU by its pixel count instead of a plain mean.
    NaN when there is no ground-truth segment to cover.
    """
    g, p = _pair(gt, pred)
    gl, _, iou = _iou_table(g, p)
    keep = gl > 0 if foreground_only else np.ones(len(gl), dtype=bool)
    if not keep.any():
        return float("nan")
    best = iou[keep].max(axis=1)
    if not weighted:
        return float(best.mean())
    area = np.array([(g == lab).sum() for lab in gl[keep]], dtype=float)
    return float((best * area).sum() / area.sum())


def background_iou(gt: np.ndarray, pred: np.ndarray) -> float:
    """IoU of predicted background (0) and ground-truth background (0); 1 if both are empty."""
    g, p = _pair(gt, pred)
    a, b = g == 0, p == 0
    union = np.logical_or(a, b).sum()
    if union == 0:
        return 1.0
    return float(np.logical_and(a, b).sum() / union)


@dataclass
class SegmentationScores:
    """Per-image segmentation scores (NaN where undefined, e.g. ARI-FG without foreground)."""

    ari: float
    ari_fg: float
    msc: float
    msc_fg: float
    msc_fg_weighted: float
    bg_iou: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def segmentation_scores(gt: np.ndarray, pred: np.ndarray) -> SegmentationScores:
    """All segmentation scores of one image."""
    return SegmentationScores(
        ari=ari(gt, pred),
        ari_fg=ari_fg(gt, pred),
        msc=msc(gt, pred),
        msc_fg=msc(gt, pred, foreground_only=True),
        msc_fg_weighted=msc(gt, pred, foreground_only=True, weighted=True),
        bg_iou=background_iou(gt, pred),
    )


def mean_scores(rows: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """Mean, std and count (NaNs skipped) of each key over per-image score dicts."""
    out: dict[str, dict[str, float]] = {}
    if not rows:
        return out
    for key in rows[0]:
        v = np.array([r[key] for r in rows], dtype=float)
        v = v[np.isfinite(v)]
        out[key] = {
            "mean": float(v.mean()) if len(v) else float("nan"),
            "std": float(v.std()) if len(v) else float("nan"),
            "n": int(len(v)),
        }
    return out
