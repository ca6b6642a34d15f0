"""Mask-based multi-object tracking metrics (MOT16 protocol as Weis et al. 2021 and thesis Table 4.2 use it).

Per frame, ground-truth and predicted instance masks are compared by IoU; the distance given to
``motmetrics`` is 1 - IoU, and pairs with IoU <= 0.5 may not be matched. Masks of 5 pixels or fewer
are dropped on both sides first. The figures are reported the way Weis et al.'s evaluation code does:
MOTA x 100, MOTP = mean matched IoU x 100, matches / ID switches / false positives / misses as a
percentage of all ground-truth object occurrences, and MT (mostly tracked: matched with the same
track for >= 80% of its frames) / MD (mostly detected: matched by any track for >= 80%) as a
percentage of the ground-truth objects.

Videos are accumulated into one ``MOTAccumulator`` with ids made unique per video, so an object id
reused by the next video is never taken for the same object.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import motmetrics as mm
import numpy as np

from workcell.errors import InputError

MIN_MASK_PIXELS = 5  # masks with <= this many pixels are dropped (reference: min_num_pix = 5)
IOU_THRESHOLD = 0.5  # a match needs IoU > this
MOSTLY_RATIO = 0.8  # mostly tracked / detected: >= 80% of an object's frames


def masks_from_labels(label_image: np.ndarray, ignore: Iterable[int] = (0,)) -> dict[int, np.ndarray]:
    """(H, W) label image -> {label: (H, W) bool mask} for every label not in ``ignore``."""
    lab = np.asarray(label_image)
    skip = set(int(i) for i in ignore)
    return {int(v): lab == v for v in np.unique(lab) if int(v) not in skip}


def mask_iou_matrix(gt: list[np.ndarray], pred: list[np.ndarray]) -> np.ndarray:
    """(len(gt), len(pred)) IoU of boolean masks."""
    if not gt or not pred:
        return np.zeros((len(gt), len(pred)))
    G = np.stack([m.ravel() for m in gt]).astype(np.float32)
    P = np.stack([m.ravel() for m in pred]).astype(np.float32)
    inter = G @ P.T
    union = G.sum(1)[:, None] + P.sum(1)[None, :] - inter
    return inter / np.maximum(union, 1.0)


@dataclass
class MOTScores:
    """Tracking scores, in the units of thesis Table 4.2 (percentages)."""

    mota: float
    motp: float
    matches: float
    id_switches: float
    false_positives: float
    misses: float
    mostly_detected: float
    mostly_tracked: float
    num_objects: int  # ground-truth object occurrences (object x frame)
    num_unique_objects: int
    num_frames: int
    num_matches: int
    num_switches: int
    num_false_positives: int
    num_misses: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


class MOTEvaluator:
    """Accumulate mask-based tracking events over videos, then ``summary()``.

    Call ``start_video()`` before each video, then ``add_frame(gt, pred)`` per frame with
    ``{id: bool mask}`` dicts (or label images via ``add_label_frame``).
    """

    def __init__(self, min_pixels: int = MIN_MASK_PIXELS, iou_threshold: float = IOU_THRESHOLD) -> None:
        self.min_pixels = min_pixels
        self.iou_threshold = iou_threshold
        self.acc = mm.MOTAccumulator(auto_id=False)
        self._video = -1
        self._frame = 0
        self._gt_ids: dict[tuple[int, object], int] = {}  # (video, id) -> integer id (motmetrics wants numbers)
        self._pred_ids: dict[tuple[int, object], int] = {}

    @staticmethod
    def _uid(table: dict[tuple[int, object], int], video: int, key: object) -> int:
        return table.setdefault((video, key), len(table) + 1)

    def start_video(self) -> None:
        self._video += 1

    def add_frame(self, gt: dict, pred: dict) -> None:
        if self._video < 0:
            self.start_video()
        g_ids = [k for k, m in gt.items() if int(np.count_nonzero(m)) > self.min_pixels]
        p_ids = [k for k, m in pred.items() if int(np.count_nonzero(m)) > self.min_pixels]
        shapes = {np.shape(gt[k]) for k in g_ids} | {np.shape(pred[k]) for k in p_ids}
        if len(shapes) > 1:
            raise InputError(f"masks of one frame differ in shape: {sorted(shapes)}")
        iou = mask_iou_matrix([np.asarray(gt[k], bool) for k in g_ids], [np.asarray(pred[k], bool) for k in p_ids])
        dist = 1.0 - iou
        dist[iou <= self.iou_threshold] = np.nan
        v = self._video
        self.acc.update(
            [self._uid(self._gt_ids, v, k) for k in g_ids],
            [self._uid(self._pred_ids, v, k) for k in p_ids],
            dist,
            frameid=self._frame,
        )
        self._frame += 1

    def add_label_frame(self, gt_labels: np.ndarray, pred_labels: np.ndarray) -> None:
        """Frame given as (H, W) label images, 0 = background on both sides."""
        self.add_frame(masks_from_labels(gt_labels), masks_from_labels(pred_labels))

    def summary(self) -> MOTScores:
        mh = mm.metrics.create()
        s = mh.compute(
            self.acc,
            metrics=[
                "num_frames",
                "mota",
                "motp",
                "num_matches",
                "num_switches",
                "num_false_positives",
                "num_misses",
                "num_objects",
                "num_unique_objects",
            ],
            name="acc",
        ).iloc[0]
        n = int(s["num_objects"])
        df = self.acc.mot_events
        df = df[~df.Type.isin(["RAW", "MIGRATE", "TRANSFER", "ASCEND"])]
        freq = df.OId.dropna().value_counts()
        n_obj = len(freq)
        tracked = df[df.Type == "MATCH"].OId.value_counts().reindex(freq.index, fill_value=0) / freq
        detected = df[df.Type != "MISS"].OId.dropna().value_counts().reindex(freq.index, fill_value=0) / freq

        def pct(x: float) -> float:
            return float(100.0 * x / n) if n else float("nan")

        motp = float(s["motp"])
        return MOTScores(
            mota=float(100.0 * s["mota"]) if n else float("nan"),
            motp=float(100.0 * (1.0 - motp)) if np.isfinite(motp) else float("nan"),
            matches=pct(s["num_matches"]),
            id_switches=pct(s["num_switches"]),
            false_positives=pct(s["num_false_positives"]),
            misses=pct(s["num_misses"]),
            mostly_detected=float(100.0 * (detected >= MOSTLY_RATIO).sum() / n_obj) if n_obj else float("nan"),
            mostly_tracked=float(100.0 * (tracked >= MOSTLY_RATIO).sum() / n_obj) if n_obj else float("nan"),
            num_objects=n,
            num_unique_objects=int(s["num_unique_objects"]),
            num_frames=int(s["num_frames"]),
            num_matches=int(s["num_matches"]),
            num_switches=int(s["num_switches"]),
            num_false_positives=int(s["num_false_positives"]),
            num_misses=int(s["num_misses"]),
        )


def mot_scores(videos: Iterable[tuple[np.ndarray, np.ndarray]], **kwargs) -> MOTScores:
    """Score videos given as (gt_labels (T, H, W), pred_labels (T, H, W)) pairs of label images."""
    ev = MOTEvaluator(**kwargs)
    for gt, pred in videos:
        gt, pred = np.asarray(gt), np.asarray(pred)
        if gt.shape != pred.shape or gt.ndim != 3:
            raise InputError(f"video label arrays must both be (T, H, W), got {gt.shape} and {pred.shape}")
        ev.start_video()
        for t in range(gt.shape[0]):
            ev.add_label_frame(gt[t], pred[t])
    return ev.summary()
