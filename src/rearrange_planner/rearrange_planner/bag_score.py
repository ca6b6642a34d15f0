"""Score a recorded rearrangement session from its bag alone (no live system).

The goal moment is the stamp of the planner's first published perception
(/rearrange_planner/objects, stamped with the goal frame's stamp); the goal positions are the
simulator's ground truth (/sim/ground_truth/objects) of that frame, the final positions the last
ground truth in the bag. The per-object errors use the same metric as the live demo
(workcell.metrics.rearrangement: planar distance, 1 m off-table penalty), so a demo's bag
reproduces the numbers the demo printed.

    python -m rearrange_planner.bag_score BAG_DIR
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from workcell import constants as C
from workcell.errors import BagError, WorkcellError


def _objects(data: bytes) -> tuple[int, dict]:
    from rclpy.serialization import deserialize_message
    from vision_msgs.msg import Detection3DArray

    from workcell.ros.conversions import detection3d_array_to_objects, stamp_to_ns

    msg = deserialize_message(data, Detection3DArray)
    return stamp_to_ns(msg.header.stamp), {o.id: o for o in detection3d_array_to_objects(msg)}


def score_bag(path: str | Path) -> dict:
    """Per-object goal / final ground truth and errors of the session recorded in ``path``."""
    from rearrange_planner.demo import _yaw_error_deg
    from rearrange_planner.node import TOPIC_OBJECTS
    from workcell.bags.reader import BagReader
    from workcell.metrics.rearrangement import TableExtent, rearrangement_errors

    with BagReader(path) as bag:
        missing = [t for t in (TOPIC_OBJECTS, C.TOPIC_GT_OBJECTS) if t not in bag.topics]
        if missing:
            raise BagError(f"{path}: not a rearrangement session bag (no {', '.join(missing)})")
        goal_stamp = None
        gt: list[tuple[int, dict]] = []
        for m in bag.messages([TOPIC_OBJECTS, C.TOPIC_GT_OBJECTS]):
            if m.topic == TOPIC_OBJECTS and goal_stamp is None:
                goal_stamp = _objects(m.data)[0]
            elif m.topic == C.TOPIC_GT_OBJECTS:
                gt.append(_objects(m.data))
    if goal_stamp is None or not gt:
        raise BagError(f"{path}: no planner perception or no ground truth recorded")
    at_goal = [g for s, g in gt if s == goal_stamp]
    if not at_goal:
        raise BagError(f"{path}: no ground truth with the goal frame's stamp {goal_stamp}")
    goal, final = at_goal[0], gt[-1][1]
    table = TableExtent()
    rows = []
    for name, g in goal.items():
        f = final.get(name)
        fp = np.asarray(f.pose.position, float) if f is not None else np.array([9.0, 9.0, -9.0])
        err = float(rearrangement_errors(fp[None], np.asarray(g.pose.position, float)[None], table)[0])
        yerr = _yaw_error_deg(name, g.pose.quaternion, f.pose.quaternion) if f is not None else 180.0
        rows.append({"name": name, "goal_xy": np.asarray(g.pose.position[:2]).tolist(), "final_xy": fp[:2].tolist(),
                     "distance_m": err, "yaw_error_deg": yerr, "on_table": bool(table.on_table(fp)[0])})
    return {"bag": str(path), "goal_stamp_ns": goal_stamp, "objects": rows,
            "mean_distance_m": float(np.mean([r["distance_m"] for r in rows])) if rows else math.nan}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rearrange_planner.bag_score", description=__doc__)
    parser.add_argument("bag", help="bag directory of a demo / rearrangement session")
    args = parser.parse_args(argv)
    try:
        res = score_bag(args.bag)
    except WorkcellError as exc:
        print(f"bag_score: error: {exc}", file=sys.stderr)
        return 1
    for r in res["objects"]:
        print(f"{r['name']:<18} distance to goal {r['distance_m'] * 100:6.1f} cm   yaw error {r['yaw_error_deg']:5.1f} deg")
    print(f"mean final distance to goal: {res['mean_distance_m']:.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
