"""The planner in-process against `sim_bridge.core` (no DDS): perception, robot and episodes.

- `SimCamera`: a frame source rendering the simulated camera (noise on), keeping the last shot.
- `oracle_perception`: the scripted oracle - ground-truth poses and identities (one-hot latents
  by object name, true symmetry), the planner's upper bound.
- `SimRobot`: the PickPlace interface on `Workcell.pick_place`, which plans from the request alone
  (the perceived box, the place pose, the other objects' perceived boxes), so perception errors
  show up in the grasp and the placement, as on a robot.
- `run_episode`: goal layout -> goal frame -> start layout -> rearrange -> scored by ground truth.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from rearrange_planner.config import PlannerConfig
from rearrange_planner.core import PipelinePerception, Rearranger, goal_from_observation
from rearrange_planner.records import (
    EpisodeResult,
    Goal,
    Observation,
    PickPlaceOutcome,
    PickPlaceRequest,
    SceneObject,
    StepRecord,
    wrap_angle,
)
from rearrange_planner.tasks import LAYOUT_ATTEMPTS, TaskSpec, layout_graspable
from workcell.errors import SimError
from workcell.geometry import yaw_of_quaternion
from workcell.metrics.rearrangement import TableExtent, rearrangement_errors
from workcell.records import ObjectState, Symmetry


def _state_yaw(obj: ObjectState) -> float:
    return yaw_of_quaternion(obj.pose.quaternion)


class SimCamera:
    """Frame source: renders the workcell's camera; ``last`` is the last SimFrame (with ground truth)."""

    def __init__(self, wc, noise: bool = True) -> None:  # noqa: ANN001 (sim_bridge.core.Workcell)
        self.wc = wc
        self.noise = noise
        self.last = None

    def __call__(self):  # noqa: ANN204 -> RGBDFrame
        self.last = self.wc.render(noise=self.noise)
        return self.last.frame


def identity_latents(names: list[str]) -> dict[str, np.ndarray]:
    """One-hot latent per object name (the oracle's perfect identities)."""
    eye = np.eye(len(names), dtype=np.float32)
    return {n: eye[i] for i, n in enumerate(sorted(names))}


@dataclass
class OraclePerception:
    """Ground-truth poses and identities of the objects on the table (the scripted oracle).

    A box without rotational symmetry gets yaw period pi, as the benchmark scores it (a half-turned
    box counts as at its goal, see yaw_error_gt) and as the learned perceptions see it; so the
    planner may put it down after a half turn when the exact heading is out of the wrist's reach.
    """

    wc: object
    names: list[str]
    camera: SimCamera | None = None  # when set, a frame is rendered too (for reports)

    def __post_init__(self) -> None:
        self.latents = identity_latents(self.names)

    def observe(self) -> Observation:
        frame = self.camera() if self.camera is not None else None
        states = self.wc.objects()  # type: ignore[attr-defined]
        objs = [SceneObject.from_state(s, self.latents[s.name]) for s in states if s.name in self.latents]
        bodies = getattr(self.wc, "bodies", {})
        objs = [replace(o, yaw_period=math.pi) if o.yaw_period > math.pi and o.id in bodies
                and bodies[o.id].spec.kind == "box" else o for o in objs]
        return Observation(objects=objs, frame=frame, stamp_ns=frame.stamp_ns if frame is not None else 0)


def oracle_perception(wc, task: TaskSpec, camera: SimCamera | None = None) -> OraclePerception:  # noqa: ANN001
    return OraclePerception(wc, list(task.objects), camera)


@dataclass
class SimRobot:
    """PickPlace in-process on the simulator: ``Workcell.pick_place`` with the request's perceived
    box, place pose and obstacles (the other objects' perceived boxes), exactly as the
    /sim_bridge/pick_place action does: it grasps at the given box, turns it by (place yaw - pick
    yaw, modulo a half turn) and puts its centre at the place position. The object id goes along
    for messages (an id naming a simulator object, the oracle's, names the body the errors are
    reported on).
    """

    wc: object
    home_after: bool = True
    home_steps: int = 360
    home_lift_z: float = 0.40
    log: list[dict] = field(default_factory=list)

    def go_home(self) -> None:
        """The arm back to its home pose, out of the camera's view (sim_bridge.core.pickplace.go_home,
        as the sim_bridge node does after every pick-and-place)."""
        from sim_bridge.core.pickplace import go_home

        go_home(self.wc, lift_z=self.home_lift_z, steps=self.home_steps)

    def __call__(self, request: PickPlaceRequest) -> PickPlaceOutcome:
        xy = request.place_pose.position[:2]
        yaw = yaw_of_quaternion(request.place_pose.quaternion)
        t0 = time.perf_counter()
        try:
            res = self.wc.pick_place(request.object_id, place_xy=(float(xy[0]), float(xy[1])), place_yaw=float(yaw),  # type: ignore[attr-defined]
                                     pick_pose=request.pick_pose, size=np.asarray(request.object_size, float),
                                     obstacles=list(request.obstacles))
        except SimError as exc:
            return PickPlaceOutcome(False, "invalid_goal", str(exc))
        if self.home_after and res.phases[-1:] != ["plan"]:
            self.go_home()  # the arm leaves the camera's view before the planner looks again
        # a motion that ran to the end (released and retreated) but left the object off the driver's
        # own tolerance is a completed move: the planner re-perceives and judges the placement itself
        completed = bool(res.success) or "retreat" in res.phases
        failure = "" if completed else res.failure.name.lower()
        self.log.append({"object": res.object_name, "place_xy": [float(xy[0]), float(xy[1])], "place_yaw": float(yaw),
                         "success": completed, "failure": failure, "message": res.message,
                         "seconds": time.perf_counter() - t0})
        return PickPlaceOutcome(completed, failure, str(res.message), res.final_pose)


# --- episodes -----------------------------------------------------------------------------------


@dataclass
class ObjectScore:
    """Ground-truth outcome of one object: distance to its goal (penalised if off the table), yaw error."""

    name: str
    goal_xy: np.ndarray
    final_xy: np.ndarray
    error_m: float
    yaw_error_rad: float
    on_table: bool
    success: bool


@dataclass
class EpisodeScore:
    task: str
    seed: int
    perception: str
    result: EpisodeResult
    objects: list[ObjectScore]
    seconds: float
    goal_shot: object = None  # SimFrame of the goal (for reports)
    start_shot: object = None
    final_shot: object = None
    goal_observation: Observation | None = None

    @property
    def errors(self) -> np.ndarray:
        return np.array([o.error_m for o in self.objects])


def yaw_error_gt(a: ObjectState, b: ObjectState) -> float:
    """Yaw difference between two ground-truth poses of one object (radians), symmetry-aware:
    0 for objects symmetric about z, and modulo a half turn for the others (the box-shaped
    objects of the tasks look alike after a half turn up to their texture, which a
    box-based pose cannot resolve; the thesis's metric is position only)."""
    sym = Symmetry(a.symmetry)
    if sym in (Symmetry.Z, Symmetry.FULL):
        return 0.0
    return abs(wrap_angle(_state_yaw(a) - _state_yaw(b), math.pi))


def score_objects(goal_states: list[ObjectState], final_states: list[ObjectState], table: TableExtent,
                  position_tol_m: float, yaw_tol_rad: float) -> list[ObjectScore]:
    final = {s.name: s for s in final_states}
    out = []
    for g in goal_states:
        f = final.get(g.name)
        fpos = np.asarray(f.pose.position, float) if f is not None else np.array([1e3, 1e3, -1e3])
        err = float(rearrangement_errors(fpos[None], np.asarray(g.pose.position, float)[None], table)[0])
        on = bool(table.on_table(fpos)[0])
        yerr = yaw_error_gt(g, f) if f is not None else math.pi
        out.append(ObjectScore(g.name, np.asarray(g.pose.position[:2]), fpos[:2], err, yerr, on,
                               on and err <= position_tol_m and yerr <= yaw_tol_rad))
    return out


def table_extent(wc) -> TableExtent:  # noqa: ANN001
    """The simulator's table top (centred on the world origin, SimConfig.table_size) for the metric."""
    tx, ty = wc.cfg.table_size
    return TableExtent(x_min=-tx / 2, x_max=tx / 2, y_min=-ty / 2, y_max=ty / 2, surface_z=0.0)


PerceptionFactory = Callable[[object, TaskSpec, SimCamera], object]


def choose_layouts(wc, task: TaskSpec, seed: int, config: PlannerConfig) -> tuple[int, int]:  # noqa: ANN001
    """(goal seed, start seed) of the episode: each the first of its replacement seeds whose layout is graspable."""
    out = []
    for side in (0, 1):  # goal, start
        for attempt in range(LAYOUT_ATTEMPTS):
            s = task.layout_seeds(seed, attempt)[side]
            if layout_graspable(wc.reset(seed=s, names=list(task.objects)), config):
                out.append(s)
                break
        else:
            raise SimError(f"no graspable {('goal', 'start')[side]} layout for episode seed {seed} in {LAYOUT_ATTEMPTS} attempts")
    return out[0], out[1]


def run_episode(
    wc, task: TaskSpec, seed: int, perception: str, config: PlannerConfig, pipeline: object | None = None,  # noqa: ANN001
    on_step: Callable[[StepRecord], None] | None = None, keep_shots: bool = False,
) -> EpisodeScore:
    """One scenario of a task: build the goal layout, parse its frame as the goal, build the start layout
    (same objects elsewhere), rearrange with the given perception ("oracle" or a pipeline), score by ground truth.
    """
    t0 = time.perf_counter()
    goal_seed, start_seed = choose_layouts(wc, task, seed, config)
    camera = SimCamera(wc)
    if perception == "oracle":
        percept = oracle_perception(wc, task, camera if keep_shots else None)
    else:
        if pipeline is None:
            raise SimError(f"perception {perception!r} needs a pipeline")
        pipeline.reset()  # type: ignore[attr-defined]
        percept = PipelinePerception(pipeline, camera, config.tolerance.square_ratio)
    goal_states = wc.reset(seed=goal_seed, names=list(task.objects))
    goal_obs = percept.observe()
    goal_shot = camera.last
    goal: Goal = goal_from_observation(goal_obs, source=f"sim seed {goal_seed}")
    wc.reset(seed=start_seed, names=list(task.objects))
    start_shot = camera() if keep_shots else None
    if perception != "oracle":
        pipeline.reset()  # type: ignore[attr-defined]
    robot = SimRobot(wc)
    result = Rearranger(percept, robot, config).run(goal, on_step=on_step)
    final_states = wc.objects()
    final_shot = camera() if keep_shots else None
    scores = score_objects(goal_states, final_states, table_extent(wc), config.tolerance.position_m,
                           config.tolerance.yaw_rad if config.tolerance.check_yaw else math.inf)
    return EpisodeScore(task.name, seed, perception, result, scores, time.perf_counter() - t0,
                        goal_shot if keep_shots else None, start_shot, final_shot, goal_obs if keep_shots else None)
