"""The rearrangement loop: perceive, match to the goal, decide, pick-and-place, repeat.

The core talks to the world through two small interfaces, so the same code runs
in-process against `sim_bridge.core` (benchmark, fast tests) and against ROS (the node):

- `Perception`: ``observe() -> Observation`` (the objects as the planner sees them now);
  `PipelinePerception` wraps any `workcell.pipelines` pipeline and a frame source.
- `Robot`: a callable ``(PickPlaceRequest) -> PickPlaceOutcome`` (the PickPlace action).

No rclpy, no simulator import here.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rearrange_planner.config import HandConfig, PlannerConfig
from rearrange_planner.matching import match_objects
from rearrange_planner.policy import PolicyState, decide, object_key, placed_goals
from rearrange_planner.records import (
    ActionKind,
    EpisodeResult,
    Goal,
    Observation,
    PickPlaceOutcome,
    PickPlaceRequest,
    SceneObject,
    StepRecord,
)
from workcell.errors import InputError, WorkcellError
from workcell.geometry import quaternion_from_yaw
from workcell.records import Pose, RGBDFrame, SceneEstimate

log = logging.getLogger(__name__)


class Perception(Protocol):
    """Where the planner's view of the scene comes from."""

    def observe(self) -> Observation:
        """The objects now. Raises workcell.errors.WorkcellError when perception fails."""
        ...


class Robot(Protocol):
    """Anything that runs a pick-and-place (the PickPlace action, or the simulator in-process)."""

    def __call__(self, request: PickPlaceRequest) -> PickPlaceOutcome: ...


FrameSource = Callable[[], RGBDFrame]


def objects_from_scene(scene: SceneEstimate, square_ratio: float = 0.2, max_bottom_m: float = 0.04) -> list[SceneObject]:
    """Objects of a SceneEstimate the planner can use: those with a box and a latent, resting on
    the table (box bottom at most ``max_bottom_m`` above z = 0, the table surface of `world`);
    anything higher, such as the robot's hand above the table, is not an object to rearrange."""
    out = []
    for o in scene.objects:
        if o.pose is None or o.size is None or o.latent is None:
            continue
        so = SceneObject.from_estimate(o, square_ratio)
        if float(so.position[2]) - so.height / 2 > max_bottom_m:
            continue
        out.append(so)
    return out


@dataclass
class PipelinePerception:
    """A perception pipeline (workcell.pipelines) run on frames from a frame source.

    pipeline: object with ``process(RGBDFrame) -> SceneEstimate``; frames: callable giving a
    fresh frame (a live capture, taken after the last motion ended). square_ratio, max_bottom_m:
    see SceneObject.from_estimate and objects_from_scene.
    """

    pipeline: object
    frames: FrameSource
    square_ratio: float = 0.2
    max_bottom_m: float = 0.04

    def perceive_frame(self, frame: RGBDFrame) -> Observation:
        scene = self.pipeline.process(frame)  # type: ignore[attr-defined]
        return Observation(objects=objects_from_scene(scene, self.square_ratio, self.max_bottom_m), frame=frame,
                           scene=scene, stamp_ns=frame.stamp_ns)

    def observe(self) -> Observation:
        return self.perceive_frame(self.frames())


def grasp_size(obj: SceneObject, hand: HandConfig) -> np.ndarray:
    """The box size sent with a pick: the perceived one, with a narrower footprint side just above the
    gripper's limit (within ``hand.grasp_width_slack_m``) brought down to the limit (see HandConfig)."""
    size = np.asarray(obj.size, float).copy()
    i = int(np.argmin(size[:2]))
    if hand.max_grasp_width_m < size[i] <= hand.max_grasp_width_m + hand.grasp_width_slack_m:
        size[i] = hand.max_grasp_width_m
    return size


def goal_from_observation(obs: Observation, source: str = "") -> Goal:
    if not obs.objects:
        raise InputError(f"the goal scene{' ' + source if source else ''} shows no objects the planner can use "
                         "(no detection with a box and a latent)")
    return Goal(objects=list(obs.objects), source=source, observation=obs)


def goal_from_frame(perception: PipelinePerception, frame: RGBDFrame, source: str = "") -> Goal:
    """Parse a goal RGB-D frame (live capture, bag frame or image files) into goal objects."""
    return goal_from_observation(perception.perceive_frame(frame), source)


StepCallback = Callable[[StepRecord], None]


class Rearranger:
    """Runs the heuristic policy until every matched object is at its goal, it is stuck, or the budget ends."""

    def __init__(self, perception: Perception, robot: Robot, config: PlannerConfig | None = None) -> None:
        self.perception = perception
        self.robot = robot
        self.config = config or PlannerConfig()

    def run(self, goal: Goal, on_step: StepCallback | None = None,
            should_stop: Callable[[], bool] | None = None) -> EpisodeResult:
        cfg = self.config
        state = PolicyState()
        steps: list[StepRecord] = []
        budget = cfg.step_budget(len(goal.objects))
        obs: Observation | None = None
        match = None
        status, message = "budget", f"step budget of {budget} pick-and-place attempts ran out"
        step = 0
        while True:
            try:
                obs = self.perception.observe()
            except WorkcellError as exc:
                status, message = ("failed" if step == 0 else "stuck"), f"perception failed: {exc}"
                log.warning(message)
                break
            match = match_objects(obs.objects, goal.objects, cfg.match)
            for m in match.ambiguous:
                log.info("ambiguous match: %s -> %s (cost %.3f, rival within %.3f)",
                         obs.objects[m.current].id, goal.objects[m.goal].id, m.cost, m.margin)
            action = decide(obs.objects, goal.objects, match, state, cfg)
            if action.kind in (ActionKind.DONE, ActionKind.STUCK):
                status, message = action.kind.value, action.reason
                break
            if step >= budget or (should_stop is not None and should_stop()):
                if step < budget:
                    status, message = "cancelled", "stopped on request"
                break
            step += 1
            cur = obs.objects[action.current]
            key = object_key(action.current, obs.objects, goal.objects, match)
            request = PickPlaceRequest(
                object_id=cur.id,
                pick_pose=cur.pose,
                object_size=grasp_size(cur, cfg.hand),
                place_pose=Pose(np.array([action.place_xy[0], action.place_xy[1], cur.position[2]]),
                                quaternion_from_yaw(action.place_yaw)),
                obstacles=tuple((o.pose, o.size) for k, o in enumerate(obs.objects) if k != action.current),
            )
            try:
                outcome = self.robot(request)
            except WorkcellError as exc:
                outcome = PickPlaceOutcome(success=False, failure="error", message=str(exc))
            if state.record(key, action.kind, outcome.success, outcome.failure, action.place_xy, cfg.max_retries):
                log.warning("giving up on %s after %d failed attempts (%s)", key, state.failures[key],
                            outcome.failure or outcome.message)
            rec = StepRecord(
                step=step, action=action, object_id=cur.id,
                goal_id=goal.objects[action.goal].id if action.goal >= 0 else "",
                outcome=outcome, n_matched=len(match.matches),
                n_placed=len(placed_goals(obs.objects, goal.objects, match, cfg.tolerance)),
            )
            steps.append(rec)
            if on_step is not None:
                on_step(rec)
        placed: list[str] = []
        if obs is not None and match is not None:
            placed = [goal.objects[j].id for j in placed_goals(obs.objects, goal.objects, match, cfg.tolerance)]
        return EpisodeResult(status=status, steps=steps, final=obs, final_match=match, placed=placed,
                             given_up=sorted(state.given_up), message=message)
