"""Pick-and-place in the real pybullet workcell: a small version of the benchmark
(`workcell bench sim`), and each failure reason the primitive reports."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim_bridge.core import CameraConfig, FailureReason, SimConfig, Workcell
from workcell.records import Pose


@pytest.fixture(scope="module")
def wc():
    with Workcell(SimConfig(camera=CameraConfig.d435(64, 48), renderer="tiny")) as w:
        yield w


def test_small_pick_place_benchmark(tmp_path):
    from sim_bridge.bench import bench_pick_place

    data = bench_pick_place(3, 2_000_000, tmp_path)
    saved = json.loads((tmp_path / "sim_pick_place.json").read_text())
    assert saved["attempts"] == 3 == len(saved["attempts_detail"])
    assert (tmp_path / "sim_pick_place.md").read_text().startswith("# Pick-and-place")
    assert data["successes"] == 3, data["attempts_detail"]
    for row in data["attempts_detail"]:
        assert row["position_error_m"] < 0.02 and row["yaw_error_deg"] < 10


def test_placed_object_is_at_target_and_others_untouched(wc):
    objs = wc.reset(seed=9, names=["gelatin_box", "apple", "tomato_soup_can"])
    before = {o.name: o.pose.position.copy() for o in objs}
    phases = []
    res = wc.pick_place("gelatin_box", place_xy=(0.05, -0.2), place_yaw=1.0, feedback=lambda p, f: phases.append((p, f)))
    assert res.success, res.message
    assert [p for p, _ in phases] == ["plan", "approach", "grasp", "lift", "move", "place", "release", "retreat"]
    assert all(0 <= f < 1 for _, f in phases)
    o = wc.object("gelatin_box")
    assert np.hypot(*(o.pose.position[:2] - [0.05, -0.2])) < 0.02
    for name in ("apple", "tomato_soup_can"):
        assert np.linalg.norm(wc.object(name).pose.position - before[name]) < 0.01


def test_failure_reasons(wc):
    objs = wc.reset(seed=9, names=["gelatin_box", "master_chef_can", "apple"])
    pos = {o.name: o.pose.position for o in objs}
    r = wc.pick_place("master_chef_can", place_xy=(0.0, 0.0), place_yaw=0.0)
    assert r.failure == FailureReason.INVALID_GOAL and "too wide" in r.message
    r = wc.pick_place("gelatin_box", place_xy=pos["apple"][:2], place_yaw=0.0)
    assert r.failure == FailureReason.COLLISION and "occupied" in r.message
    r = wc.pick_place("gelatin_box", place_xy=(0.58, 0.5), place_yaw=0.0)
    assert r.failure == FailureReason.UNREACHABLE
    r = wc.pick_place("no_such_thing", place_xy=(0.0, 0.0), place_yaw=0.0)
    assert r.failure == FailureReason.INVALID_GOAL
    r = wc.pick_place("gelatin_box", place_xy=(3.0, 0.0), place_yaw=0.0)
    assert r.failure == FailureReason.INVALID_GOAL and "off the table" in r.message
    # a pick pose where there is nothing: the fingers close on air
    empty = Pose(np.array([-0.15, 0.22, 0.03]), np.array([0.0, 0.0, 0.0, 1.0]))
    assert all(np.hypot(*(p[:2] - empty.position[:2])) > 0.1 for p in pos.values())
    r = wc.pick_place(pick_pose=empty, size=(0.03, 0.05, 0.06), place_xy=(0.0, -0.22), place_yaw=0.0)
    assert r.failure == FailureReason.GRASP_MISSED, r.message
    # abort during the motion: the object is let go and the arm retreats
    steps = [0]

    def stop() -> bool:
        steps[0] += 1
        return steps[0] > 200

    r = wc.pick_place("gelatin_box", place_xy=(0.05, -0.2), place_yaw=0.0, should_abort=stop)
    assert r.failure == FailureReason.ABORTED and not r.success
