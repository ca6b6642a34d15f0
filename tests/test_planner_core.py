"""Unit tests of the planner core: matching, the heuristic policy and the retry bound.

Hand-computed cases on a planar toy world (no simulator): the robot is a function that moves
the object it was asked to move, or fails on purpose.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rearrange_planner.config import HandConfig, MatchConfig, PlannerConfig, ToleranceConfig, WorkspaceConfig
from rearrange_planner.core import Rearranger
from rearrange_planner.matching import assign, match_objects
from rearrange_planner.policy import (
    PolicyState,
    blockers_of,
    buffer_candidates,
    decide,
    pick_blockers,
    place_yaw,
    rectangle_corners,
    rectangles_overlap,
    yaw_error,
)
from rearrange_planner.records import ActionKind, Goal, Observation, PickPlaceOutcome, SceneObject
from workcell.errors import ConfigError, InputError
from workcell.geometry import yaw_of_quaternion

WS = WorkspaceConfig(x_min=0.3, x_max=0.7, y_min=-0.3, y_max=0.3, robot_base_xy=(0.0, 0.0), reach_min_m=0.0,
                     reach_max_m=2.0, buffer_band_m=0.06)
NO_HAND = HandConfig(enabled=False)  # footprint-only tests of the policy logic


def obj(name: str, x: float, y: float, yaw: float = 0.0, latent=None, ext=(0.06, 0.06), period=math.pi) -> SceneObject:
    """A test object; one with yaw period 0 may be grasped from any direction."""
    if latent is None:
        latent = np.eye(8)[sum(map(ord, name)) % 8]
    return SceneObject(id=name, position=np.array([x, y, 0.05]), yaw=yaw, extent=np.array(ext), height=0.1,
                       latent=np.asarray(latent, np.float32), yaw_period=period)


# --- matching -------------------------------------------------------------------------------


def test_hungarian_beats_greedy_and_rejects_over_threshold():
    # greedy on row 0 would take goal 0 (0.1) and force row 1 onto goal 1 (0.9): total 1.0;
    # the assignment takes (0,1) + (1,0): 0.2 + 0.2 = 0.4
    cost = np.array([[0.1, 0.2], [0.2, 0.9]])
    res = assign(cost, MatchConfig(max_cost=0.5))
    assert sorted((m.current, m.goal) for m in res.matches) == [(0, 1), (1, 0)]
    # with a threshold below 0.2 both pairs are rejected, and both sides are unmatched
    res = assign(cost, MatchConfig(max_cost=0.15))
    assert res.matches == [] and len(res.rejected) == 2
    assert res.unmatched_current == [0, 1] and res.unmatched_goal == [0, 1]


def test_distractor_is_rejected_and_ambiguity_reported():
    e = np.eye(4)
    current = [obj("a", 0.4, 0, latent=e[0]), obj("b", 0.5, 0, latent=e[1]), obj("junk", 0.6, 0, latent=e[3])]
    goal = [obj("A", 0.4, 0.1, latent=e[0]), obj("B", 0.5, 0.1, latent=e[1] + 0.05 * e[0])]
    res = match_objects(current, goal, MatchConfig(metric="cosine", max_cost=0.3, ambiguity_margin=0.05))
    assert [(m.current, m.goal) for m in res.matches] == [(0, 0), (1, 1)]
    assert res.unmatched_current == [2] and res.unmatched_goal == []
    assert res.ambiguous == []
    # two identical-looking objects: the match is flagged ambiguous
    twins = [obj("a", 0.4, 0, latent=e[0]), obj("a2", 0.5, 0, latent=e[0] * 1.01)]
    res = match_objects(twins, [obj("A", 0.4, 0.1, latent=e[0]), obj("A2", 0.5, 0.1, latent=e[0])], MatchConfig())
    assert len(res.matches) == 2 and len(res.ambiguous) == 2


def test_l2_metric_and_bad_latents():
    current = [obj("a", 0.4, 0, latent=[0, 0]), obj("b", 0.5, 0, latent=[3, 0])]
    goal = [obj("B", 0.4, 0.1, latent=[2.9, 0]), obj("A", 0.5, 0.1, latent=[0.1, 0])]
    res = match_objects(current, goal, MatchConfig(metric="l2", max_cost=0.5))
    assert sorted((m.current, m.goal) for m in res.matches) == [(0, 1), (1, 0)]
    with pytest.raises(InputError, match="dims"):
        match_objects(current, [obj("x", 0, 0, latent=[1, 2, 3])], MatchConfig())
    with pytest.raises(ConfigError):
        MatchConfig(metric="manhattan")


# --- geometry and tolerances ------------------------------------------------------------------


def test_rectangle_overlap_sat():
    a = rectangle_corners(np.array([0.0, 0.0]), 0.0, np.array([0.1, 0.1]))
    assert rectangles_overlap(a, rectangle_corners(np.array([0.09, 0.0]), 0.0, np.array([0.1, 0.1])))
    assert not rectangles_overlap(a, rectangle_corners(np.array([0.11, 0.0]), 0.0, np.array([0.1, 0.1])))
    # a 45 degree square whose corner would touch the axis-aligned box only if it were unrotated
    b = rectangle_corners(np.array([0.125, 0.125]), math.pi / 4, np.array([0.1, 0.1]))
    assert not rectangles_overlap(a, b)


def test_symmetry_aware_yaw():
    box = obj("box", 0.4, 0, yaw=0.1, period=math.pi)
    goal_flipped = obj("G", 0.4, 0, yaw=0.1 + math.pi)
    assert yaw_error(box, goal_flipped) == pytest.approx(0.0, abs=1e-9)
    assert place_yaw(box, goal_flipped) == pytest.approx(0.1)  # no half turn needed
    can = obj("can", 0.4, 0, yaw=0.0, period=0.0)
    assert yaw_error(can, obj("G", 0.4, 0, yaw=1.0, period=0.0)) == 0.0
    plain = obj("p", 0.4, 0, yaw=0.0, period=2 * math.pi)
    assert yaw_error(plain, obj("G", 0.4, 0, yaw=3.0, period=2 * math.pi)) == pytest.approx(3.0)


def test_buffer_places_lie_on_the_workspace_edge():
    pts = buffer_candidates(WS)
    assert len(pts) > 8
    band = WS.buffer_band_m
    on_edge = (np.isclose(pts[:, 0], WS.x_min + band) | np.isclose(pts[:, 0], WS.x_max - band)
               | np.isclose(pts[:, 1], WS.y_min + band) | np.isclose(pts[:, 1], WS.y_max - band))
    assert on_edge.all()
    # the reach band keeps only places the arm can reach
    ws = WorkspaceConfig()
    r = np.linalg.norm(buffer_candidates(ws) - np.array(ws.robot_base_xy), axis=1)
    assert len(r) > 8 and r.min() >= ws.reach_min_m and r.max() <= ws.reach_max_m


# --- policy -----------------------------------------------------------------------------------


def swap_scene():
    """a sits on B's goal and b on A's goal: every goal place is occupied."""
    e = np.eye(4)
    current = [obj("a", 0.45, 0.0, latent=e[0]), obj("b", 0.55, 0.0, latent=e[1])]
    goal = [obj("A", 0.55, 0.0, latent=e[0]), obj("B", 0.45, 0.0, latent=e[1])]
    return current, goal


def test_free_goal_is_placed_directly():
    e = np.eye(4)
    current = [obj("a", 0.4, 0.1, latent=e[0])]
    goal = [obj("A", 0.6, -0.1, yaw=0.3, latent=e[0])]
    cfg = PlannerConfig(hand=NO_HAND, workspace=WS)
    act = decide(current, goal, match_objects(current, goal, cfg.match), PolicyState(), cfg)
    assert act.kind is ActionKind.PLACE and act.current == 0 and act.goal == 0
    np.testing.assert_allclose(act.place_xy, [0.6, -0.1])
    assert act.place_yaw == pytest.approx(0.3)


def test_all_goals_blocked_moves_a_blocker_to_a_free_buffer_place():
    current, goal = swap_scene()
    cfg = PlannerConfig(hand=NO_HAND, workspace=WS)
    match = match_objects(current, goal, cfg.match)
    assert blockers_of(0, goal[0].xy, 0.0, current, WS.clearance_m) == [1]
    act = decide(current, goal, match, PolicyState(), cfg)
    assert act.kind is ActionKind.BUFFER
    # the buffer place is on the edge, free, and blocks neither goal
    moved = current[act.current]
    assert not blockers_of(act.current, act.place_xy, moved.yaw, current, WS.clearance_m)
    for g in goal:
        assert not rectangles_overlap(rectangle_corners(act.place_xy, moved.yaw, moved.extent),
                                      rectangle_corners(g.xy, g.yaw, g.extent))


class ToyWorld:
    """Objects on a plane; the robot moves the object nearest the pick pose, or fails on purpose."""

    def __init__(self, objects: list[SceneObject], fail_ids: tuple[str, ...] = ()):
        self.objects = {o.id: o for o in objects}
        self.fail_ids = fail_ids
        self.calls: list[str] = []

    def observe(self) -> Observation:
        return Observation(objects=list(self.objects.values()))

    def __call__(self, req) -> PickPlaceOutcome:
        name = min(self.objects, key=lambda k: np.linalg.norm(self.objects[k].xy - req.pick_pose.position[:2]))
        self.calls.append(name)
        if name in self.fail_ids:
            return PickPlaceOutcome(success=False, failure="grasp_missed", message="scripted failure")
        o = self.objects[name]
        yaw = o.yaw + (yaw_of_quaternion(req.place_pose.quaternion) - yaw_of_quaternion(req.pick_pose.quaternion))
        self.objects[name] = replace(o, position=np.array([*req.place_pose.position[:2], o.position[2]]), yaw=yaw)
        return PickPlaceOutcome(success=True)


def test_swap_episode_uses_the_buffer_then_finishes():
    current, goal = swap_scene()
    world = ToyWorld(current)
    steps = []
    res = Rearranger(world, world, PlannerConfig(hand=NO_HAND, workspace=WS)).run(Goal(goal), on_step=steps.append)
    assert res.status == "done", res.message
    assert [s.action.kind for s in res.steps] == [ActionKind.BUFFER, ActionKind.PLACE, ActionKind.PLACE]
    assert len(steps) == 3 and sorted(res.placed) == ["A", "B"]
    # the buffered object is placed last
    assert res.steps[2].object_id == res.steps[0].object_id
    for g, name in (("A", "a"), ("B", "b")):
        gx = next(o for o in goal if o.id == g).xy
        assert np.linalg.norm(world.objects[name].xy - gx) < 1e-9


def test_retries_are_bounded_and_the_episode_ends_stuck():
    e = np.eye(4)
    current = [obj("a", 0.4, 0.1, latent=e[0]), obj("b", 0.4, -0.1, latent=e[1])]
    goal = [obj("A", 0.6, 0.1, latent=e[0]), obj("B", 0.6, -0.1, latent=e[1])]
    world = ToyWorld(current, fail_ids=("a",))
    cfg = PlannerConfig(hand=NO_HAND, workspace=WS, max_retries=2, max_steps=20)
    res = Rearranger(world, world, cfg).run(Goal(goal))
    assert world.calls.count("a") == cfg.max_retries + 1  # first attempt + 2 retries
    assert res.given_up == ["A"] and res.placed == ["B"]
    assert res.status == "stuck"


def test_step_budget_ends_the_episode():
    e = np.eye(4)
    current = [obj(f"o{i}", 0.4, -0.2 + 0.1 * i, latent=e[i]) for i in range(3)]
    goal = [obj(f"G{i}", 0.6, -0.2 + 0.1 * i, latent=e[i]) for i in range(3)]
    world = ToyWorld(current)
    res = Rearranger(world, world, PlannerConfig(hand=NO_HAND, workspace=WS, max_steps=2)).run(Goal(goal))
    assert res.status == "budget" and len(res.steps) == 2 and len(res.placed) == 2


def test_object_at_goal_within_tolerance_is_left_alone():
    e = np.eye(4)
    current = [obj("a", 0.5, 0.0, yaw=0.05, latent=e[0])]
    goal = [obj("A", 0.51, 0.0, yaw=0.0, latent=e[0])]
    world = ToyWorld(current)
    res = Rearranger(world, world, PlannerConfig(hand=NO_HAND, workspace=WS, tolerance=ToleranceConfig(position_m=0.02))).run(Goal(goal))
    assert res.status == "done" and res.steps == [] and world.calls == []


def test_a_neighbour_in_the_way_of_the_hand_is_moved_to_the_buffer_first():
    e = np.eye(4)
    # a narrow box (fingers close along x, the hand body spans +-0.11 m along x) with a tall can
    # 0.09 m away along x: the footprints are apart, but the hand cannot come down on the box
    box = obj("box", 0.50, 0.0, yaw=0.0, latent=e[0], ext=(0.035, 0.11))
    can = obj("can", 0.59, 0.0, latent=e[1], ext=(0.066, 0.066), period=0.0)
    cfg = PlannerConfig(workspace=WS)
    current = [box, can]
    assert pick_blockers(0, current, cfg) == [1]
    assert pick_blockers(0, current, PlannerConfig(hand=NO_HAND, workspace=WS)) == []
    goal = [obj("BOX", 0.40, -0.2, latent=e[0], ext=(0.035, 0.11)), obj("CAN", 0.59, 0.0, latent=e[1], period=0.0)]
    act = decide(current, goal, match_objects(current, goal, cfg.match), PolicyState(), cfg)
    # the can is at its goal, so it is moved only because it blocks the box's pick
    assert act.kind is ActionKind.BUFFER and act.current == 1
    world = ToyWorld(current)
    res = Rearranger(world, world, cfg).run(Goal(goal))
    assert res.status == "done" and [s.object_id for s in res.steps] == ["can", "box", "can"]


def test_an_object_whose_yaw_does_not_matter_may_be_grasped_from_any_direction():
    """A box with a heading is grasped across its narrower side only; one whose yaw does not matter
    (yaw period 0: a can, or a perceived box that looks square) has other directions to escape a neighbour."""
    e = np.eye(4)
    # fingers close across the 0.07 m side (along y): a tall can 0.09 m away along y is in the way of that grasp
    # only; turned by 45 degrees or more the hand misses it
    brick = obj("brick", 0.50, 0.0, latent=e[0], ext=(0.078, 0.07), period=math.pi)
    can = obj("can", 0.50, 0.09, latent=e[1], ext=(0.066, 0.066), period=0.0)
    cfg = PlannerConfig(workspace=WS)
    assert pick_blockers(0, [brick, can], cfg) == [1]
    assert pick_blockers(0, [replace(brick, yaw_period=0.0), can], cfg) == []
    from workcell.records import ObjectState, Pose, Symmetry
    pose = Pose(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
    can_gt = ObjectState("tomato_soup_can", "tomato_soup_can", pose, np.array([0.066, 0.066, 0.1]), 1, Symmetry.Z)
    box_gt = ObjectState("foam_brick", "foam_brick", pose, np.array([0.05, 0.075, 0.05]), 2, Symmetry.NONE)
    assert SceneObject.from_state(can_gt, np.ones(2)).yaw_period == 0.0  # the oracle knows the can's symmetry
    assert SceneObject.from_state(box_gt, np.ones(2)).yaw_period == pytest.approx(2 * math.pi)


def test_detections_not_resting_on_the_table_are_ignored():
    from rearrange_planner.core import objects_from_scene
    from workcell.geometry import quaternion_from_yaw
    from workcell.records import ObjectEstimate, Pose, SceneEstimate

    def est(i: int, z: float, size=(0.05, 0.1, 0.08)) -> ObjectEstimate:
        return ObjectEstimate(id=str(i), mask_id=i, score=1.0, pose=Pose(np.array([0.0, 0.1 * i, z]), quaternion_from_yaw(0.3)),
                              size=np.array(size), latent=np.ones(4, np.float32))

    scene = SceneEstimate(stamp_ns=0, instance_mask=np.zeros((2, 2), np.uint16),
                          objects=[est(1, 0.04), est(2, 0.25, (0.2, 0.08, 0.1)), est(3, 0.045)])
    objs = objects_from_scene(scene)
    assert [o.id for o in objs] == ["1", "3"]  # the box floating 0.2 m up (the robot's hand) is dropped
    # the canonical yaw: along the longer footprint side (0.1 m along y turned by 0.3 rad)
    assert objs[0].extent[0] == pytest.approx(0.1) and objs[0].yaw == pytest.approx(0.3 + math.pi / 2 - math.pi)


def test_an_unreachable_place_is_retried_at_the_other_symmetric_heading_then_via_the_buffer():
    """An unreachable PLACE: the next attempt asks for goal yaw + the half turn after which a box
    looks the same (no extra move); a second one goes through a buffer place first. An object
    without such symmetry (period 2 pi) keeps its yaw."""
    from rearrange_planner.policy import flip_period

    e = np.eye(4)
    current = [obj("a", 0.4, 0.1, yaw=0.0, latent=e[0], ext=(0.1, 0.05))]
    goal = [obj("A", 0.6, -0.1, yaw=0.3, latent=e[0], ext=(0.1, 0.05))]
    cfg = PlannerConfig(hand=NO_HAND, workspace=WS)
    match = match_objects(current, goal, cfg.match)
    state = PolicyState()
    first = decide(current, goal, match, state, cfg)
    assert first.kind is ActionKind.PLACE and first.place_yaw == pytest.approx(0.3)
    state.record("A", ActionKind.PLACE, False, "unreachable", first.place_xy, cfg.max_retries)
    second = decide(current, goal, match, state, cfg)
    assert second.kind is ActionKind.PLACE and abs(abs(second.place_yaw - 0.3) - math.pi) < 1e-9
    state.record("A", ActionKind.PLACE, False, "unreachable", second.place_xy, cfg.max_retries)
    third = decide(current, goal, match, state, cfg)
    assert third.kind is ActionKind.BUFFER and third.current == 0
    # no half-turn symmetry: nothing to flip
    assert flip_period(current[0], goal[0]) == pytest.approx(math.pi)
    mug = obj("m", 0.4, 0.1, latent=e[1], period=2 * math.pi)
    assert flip_period(mug, obj("M", 0.6, 0.1, latent=e[1], period=2 * math.pi)) == 0.0


def test_a_grasp_width_just_above_the_gripper_limit_is_sent_at_the_limit():
    from rearrange_planner.core import grasp_size

    hand = HandConfig()
    just = obj("a", 0.4, 0.1, ext=(0.10, 0.085))
    np.testing.assert_allclose(grasp_size(just, hand), [0.10, hand.max_grasp_width_m, 0.1])
    fine = obj("b", 0.4, 0.1, ext=(0.10, 0.05))
    np.testing.assert_allclose(grasp_size(fine, hand), [0.10, 0.05, 0.1])
    wide = obj("c", 0.4, 0.1, ext=(0.16, 0.15))  # a bowl: refused by the robot, as it should be
    np.testing.assert_allclose(grasp_size(wide, hand), [0.16, 0.15, 0.1])
