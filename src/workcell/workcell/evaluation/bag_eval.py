"""Score perception output recorded in a bag against the simulator's ground truth in the same bag.

Pairs messages by ``header.stamp`` (every output copies the stamp of the input frame, and the sim
stamps its ground truth with the frame's stamp):

- ground truth: ``/sim/ground_truth/instance_mask`` (16UC1) and ``/sim/ground_truth/objects``
  (Detection3DArray, id = object name, class_id = catalogue name; the symmetry of each class from the
  installed object catalogues, entry points of group ``workcell.object_symmetry`` (the simulator's), else none);
- prediction: ``<ns>/instance_mask`` and, for ``/perception``, ``/perception/objects``.

Per paired frame: segmentation scores; pose accuracy where both object arrays are in ``world``;
over the whole bag: mask-based MOT with the predicted mask labels as track ids (the contract:
mask value = detection id, stable over frames).
"""

from __future__ import annotations

import functools
import importlib.metadata
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from workcell import constants as C
from workcell.errors import BagError
from workcell.evaluation.dataset_eval import EvalResult
from workcell.metrics import Box3D, MOTEvaluator, match_boxes, mean_scores, pose_accuracy, segmentation_scores
from workcell.records import Symmetry

SYMMETRY_ENTRY_POINTS = "workcell.object_symmetry"


@functools.cache
def _symmetry_providers() -> tuple[Callable[[str], Symmetry], ...]:
    """The installed object catalogues: entry points of group ``workcell.object_symmetry``, each a function
    class_id -> Symmetry that raises for an object it does not know (the simulator registers its catalogue)."""
    out = []
    for ep in importlib.metadata.entry_points(group=SYMMETRY_ENTRY_POINTS):
        try:
            out.append(ep.load())
        except Exception:  # noqa: BLE001 - a catalogue that does not load gives no symmetries
            continue
    return tuple(out)


def _symmetry(class_id: str) -> Symmetry:
    for provider in _symmetry_providers():
        try:
            return Symmetry(provider(class_id))
        except Exception:  # noqa: BLE001 - an object this catalogue does not know: ask the next one
            continue
    return Symmetry.NONE  # no catalogue knows it: scored without symmetry


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def read_bag_streams(path: Path, ns: str) -> dict[str, dict[int, Any]]:
    """{stream: {stamp_ns: decoded}} for gt_mask, gt_objects, pred_mask, pred_objects (those present)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Detection3DArray

    from workcell.bags.reader import BagReader
    from workcell.ros.conversions import detection3d_array_to_objects, image_to_mask

    ns = "/" + ns.strip("/")
    wanted = {
        C.TOPIC_GT_INSTANCE_MASK: ("gt_mask", Image),
        C.TOPIC_GT_OBJECTS: ("gt_objects", Detection3DArray),
        C.ns_topic(ns, C.REL_INSTANCE_MASK): ("pred_mask", Image),
    }
    if ns == C.NS_PERCEPTION:
        wanted[C.TOPIC_PERCEPTION_OBJECTS] = ("pred_objects", Detection3DArray)
    out: dict[str, dict[int, Any]] = {v[0]: {} for v in wanted.values()}
    frames: dict[str, str] = {}
    with BagReader(path).open() as bag:
        present = [t for t in wanted if t in bag.topics]
        for need in (C.TOPIC_GT_INSTANCE_MASK, C.ns_topic(ns, C.REL_INSTANCE_MASK)):
            if need not in present:
                raise BagError(f"{path}: no {need} topic to score (has: {', '.join(sorted(bag.topics))})")
        for m in bag.messages(present):
            key, cls = wanted[m.topic]
            msg = deserialize_message(m.data, cls)
            if cls is Image:
                out[key][_stamp(msg)] = image_to_mask(msg)
            else:
                frames[key] = msg.header.frame_id
                out[key][_stamp(msg)] = detection3d_array_to_objects(msg)
    out["frames"] = frames  # type: ignore[assignment]
    return out


def evaluate_bag(path: Path, ns: str, progress: bool = True, figures: int = 0) -> tuple[EvalResult, int]:
    s = read_bag_streams(Path(path), ns)
    stamps = sorted(set(s["gt_mask"]) & set(s["pred_mask"]))
    if not stamps:
        raise BagError(f"{path}: no frame has both a ground-truth and a predicted mask with the same stamp")
    frames = s.pop("frames")
    pose_ok = (
        "pred_objects" in s
        and "gt_objects" in s
        and {frames.get("pred_objects"), frames.get("gt_objects")} == {C.FRAME_WORLD}
    )
    seg_rows, ious, per = [], [], []
    mot = MOTEvaluator()
    mot.start_video()
    for st in tqdm(stamps, desc=f"evaluate bag {Path(path).name}", unit="frame", disable=not progress):
        gt, pred = s["gt_mask"][st], s["pred_mask"][st]
        if gt.shape != pred.shape:
            raise BagError(f"{path}: at stamp {st} the masks differ in size ({gt.shape} vs {pred.shape})")
        seg = segmentation_scores(gt, pred).as_dict()
        seg_rows.append(seg)
        mot.add_label_frame(gt, pred)
        row: dict[str, Any] = {"stamp_ns": st, **seg}
        if pose_ok and st in s["pred_objects"] and st in s["gt_objects"]:
            g = [o for o in s["gt_objects"][st] if int((gt == o.mask_id).sum()) > 0]
            gb = [Box3D.from_pose(o.pose, o.size) for o in g]
            pb = [Box3D.from_pose(o.pose, o.size) for o in s["pred_objects"][st] if o.pose is not None]
            frame_ious = [m.iou for m in match_boxes(gb, pb, [_symmetry(o.class_id) for o in g])]
            ious += frame_ious
            row["ious"] = frame_ious
        per.append(row)
    metrics: dict[str, Any] = {
        "segmentation": mean_scores(seg_rows),
        "tracking": mot.summary().as_dict(),
        "frames": {
            "paired": len(stamps),
            "gt_only": len(set(s["gt_mask"]) - set(stamps)),
            "pred_only": len(set(s["pred_mask"]) - set(stamps)),
        },
    }
    if ious:
        metrics["pose"] = {**pose_accuracy(np.asarray(ious)), "mean_iou": float(np.mean(ious)), "n_objects": len(ious)}
    else:
        metrics["pose"] = {"note": "no object arrays in world on both sides: pose not scored"}
    return EvalResult("bag", metrics, per, [], ious), len(stamps)
