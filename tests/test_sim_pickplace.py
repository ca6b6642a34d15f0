"""Pick-and-place in the real pybullet workcell: a small version of the benchmark
(`workcell bench sim`), each failure reason the primitive reports, and that the action plans from
its goal alone (perceived boxes), with ground truth left to the physics and the reported errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim_bridge.core import CameraConfig, FailureReason, SimConfig, Workcell, pickplace
from sim_bridge.core.pickplace import Box
from workcell.geometry import quaternion_from_yaw, yaw_of_quaternion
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


class _NoTruth(dict):
    """A stand-in for ``Workcell.bodies`` that fails any read: the simulator's bodies are off limits."""

    def _fail(self, *_a, **_k):
        raise AssertionError("the action read the simulator's bodies")

    __getitem__ = __contains__ = __iter__ = __len__ = get = items = keys = values = _fail


def _forbid_truth(monkeypatch, wc, bodies: bool) -> None:
    def fail(*_a, **_k):
        raise AssertionError("the action read ground truth")

    monkeypatch.setattr(Workcell, "objects", fail)
    monkeypatch.setattr(Workcell, "object", fail)
    if bodies:  # planning only: no body, pose or contact of the simulator at all
        monkeypatch.setattr(wc, "bodies", _NoTruth())
        monkeypatch.setattr(wc.client, "getBasePositionAndOrientation", fail)
        monkeypatch.setattr(wc.client, "getContactPoints", fail)


def _perceived(o, dxy=(0.0, 0.0), dyaw: float = 0.0) -> Box:
    """An upright box of ground truth ``o``, shifted by ``dxy`` and turned by ``dyaw``: a perception."""
    pos = np.asarray(o.pose.position, float) + [dxy[0], dxy[1], 0.0]
    return Box(Pose(pos, quaternion_from_yaw(yaw_of_quaternion(o.pose.quaternion) + dyaw)), o.size.copy())


def test_action_plans_from_the_perceived_box_not_the_truth(wc, monkeypatch):
    assert not hasattr(pickplace, "_find_body")
    objs = {o.name: o for o in wc.reset(seed=9, names=["potted_meat_can", "tomato_soup_can", "pudding_box"])}
    target = objs["potted_meat_can"]
    # the perception is 1 cm and 10 degrees off the truth; the obstacles are the other boxes
    box = _perceived(target, dxy=(0.0071, 0.0071), dyaw=np.deg2rad(10.0))
    obstacles = [_perceived(o) for n, o in objs.items() if n != "potted_meat_can"]
    place_xy, place_yaw = np.array([0.05, -0.2]), yaw_of_quaternion(box.pose.quaternion) + 0.6
    with monkeypatch.context() as m:
        _forbid_truth(m, wc, bodies=True)
        plan = wc.pick_place("", place_xy=place_xy, place_yaw=place_yaw, pick_pose=box.pose, size=box.size,
                             obstacles=obstacles, dry_run=True)
    assert plan.success and plan.message == "plan found", plan.message
    with monkeypatch.context() as m:
        _forbid_truth(m, wc, bodies=False)
        res = wc.pick_place("", place_xy=place_xy, place_yaw=place_yaw, pick_pose=box.pose, size=box.size,
                            obstacles=obstacles)
    # the body the finger pads held is the one reported on
    assert res.phases[-1] == "retreat" and res.object_name == "potted_meat_can", res.message
    final = wc.object("potted_meat_can")
    assert np.hypot(*(final.pose.position[:2] - place_xy)) < 0.03, res.message
    assert res.tilt < np.deg2rad(10.0)
    # the body turned by the requested 0.6 rad (the perception's 10 degrees stay in its heading)
    turn = yaw_of_quaternion(final.pose.quaternion) - yaw_of_quaternion(target.pose.quaternion)
    assert abs(pickplace._wrap(turn - 0.6, np.pi)) < np.deg2rad(8.0)
    for name in ("tomato_soup_can", "pudding_box"):
        assert np.linalg.norm(wc.object(name).pose.position - objs[name].pose.position) < 0.01


def test_turn_is_taken_modulo_a_half_turn(wc):
    objs = {o.name: o for o in wc.reset(seed=9, names=["gelatin_box", "apple"])}
    yaw0 = yaw_of_quaternion(objs["gelatin_box"].pose.quaternion)
    # a box's headings yaw and yaw + pi look alike: asked for pi + 0.3, the action turns by 0.3
    res = wc.pick_place("gelatin_box", place_xy=(0.05, -0.2), place_yaw=yaw0 + np.pi + 0.3)
    assert res.success, res.message
    turn = yaw_of_quaternion(wc.object("gelatin_box").pose.quaternion) - yaw0
    assert abs(pickplace._wrap(turn - 0.3)) < np.deg2rad(8.0) and res.yaw_error < np.deg2rad(8.0)


def test_place_onto_a_perceived_obstacle_is_refused(wc, monkeypatch):
    objs = {o.name: o for o in wc.reset(seed=9, names=["gelatin_box", "apple"])}
    box = _perceived(objs["gelatin_box"])
    free = np.array([0.05, -0.2])  # nothing stands there
    assert all(np.hypot(*(o.pose.position[:2] - free)) > 0.1 for o in objs.values())
    ghost = Box(Pose(np.array([free[0], free[1], 0.04]), np.array([0.0, 0.0, 0.0, 1.0])), np.array([0.06, 0.06, 0.08]),
                "a perceived box")
    with monkeypatch.context() as m:
        _forbid_truth(m, wc, bodies=True)
        r = wc.pick_place("gelatin_box", place_xy=free, place_yaw=0.0, pick_pose=box.pose, size=box.size,
                          obstacles=[ghost], dry_run=True)
        assert r.failure == FailureReason.COLLISION and "occupied by a perceived box" in r.message, r.message
        # an empty obstacle list: no known obstacles, the same target plans
        r = wc.pick_place("gelatin_box", place_xy=free, place_yaw=0.0, pick_pose=box.pose, size=box.size,
                          obstacles=[], dry_run=True)
        assert r.success, r.message
        # a goal without the object's box is refused
        r = wc.pick_place("", place_xy=free, place_yaw=0.0, pick_pose=box.pose, size=(0.0, 0.0, 0.0))
        assert r.failure == FailureReason.INVALID_GOAL and "size" in r.message
