"""Typed records of the planner: what it perceives, what it decides, what happened.

Pure numpy; no rclpy, no simulator. Positions are `world` metres, yaw is about world z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from workcell.geometry import quaternion_from_yaw, quaternion_to_matrix
from workcell.records import ObjectEstimate, ObjectState, Pose, RGBDFrame, SceneEstimate, Symmetry

TWO_PI = 2.0 * math.pi


def wrap_angle(a: float, period: float = TWO_PI) -> float:
    """``a`` wrapped into [-period/2, period/2)."""
    return float((a + period / 2.0) % period - period / 2.0)


def upright_footprint(pose: Pose, size: np.ndarray) -> tuple[float, float, float, float]:
    """Planar footprint of a box: (yaw, extent along yaw, extent across yaw, height).

    The box axis closest to world z is taken as "up" (minimum-volume boxes come with their
    axes in any order); the yaw is the heading of the first of the two other axes.
    """
    R = quaternion_to_matrix(pose.quaternion)
    size = np.asarray(size, dtype=float)
    up = int(np.argmax(np.abs(R[2, :])))
    a, b = [k for k in range(3) if k != up]
    yaw = math.atan2(R[1, a], R[0, a])
    return yaw, float(size[a]), float(size[b]), float(size[up])


@dataclass(frozen=True)
class SceneObject:
    """One object as the planner sees it, upright on the table.

    id: perception's object id (or the simulator's name for the oracle).
    position: (3,) box centre in `world`. yaw: heading about world z of the footprint's first side.
    extent: (2,) footprint side lengths (along yaw, across yaw); height: box height (metres).
    latent: (D,) appearance latent used for matching.
    yaw_period: the object looks the same after turning by this (2 pi: no symmetry, pi: a box,
        pi/2: a square box); 0 means yaw does not matter (cylinders, spheres).
    """

    id: str
    position: np.ndarray
    yaw: float
    extent: np.ndarray
    height: float
    latent: np.ndarray
    yaw_period: float = TWO_PI

    @property
    def xy(self) -> np.ndarray:
        return np.asarray(self.position[:2], dtype=float)

    @property
    def size(self) -> np.ndarray:
        """(3,) box size in the upright frame of `pose`."""
        return np.array([self.extent[0], self.extent[1], self.height], dtype=float)

    @property
    def pose(self) -> Pose:
        """Upright box pose: centre + yaw (what PickPlace gets as the pick pose)."""
        return Pose(np.asarray(self.position, dtype=float), quaternion_from_yaw(self.yaw))

    @staticmethod
    def from_estimate(obj: ObjectEstimate, square_ratio: float = 0.2) -> SceneObject:
        """From perception: a minimum-volume box, symmetric under a half turn.

        The yaw is canonical: the heading of the longer footprint side (a box estimator may
        return its axes in any order). When the two sides differ by less than ``square_ratio``
        (cans, fruit, square boxes) the heading is not observable from the box, so yaw is not
        checked for that object (yaw_period 0).
        """
        if obj.pose is None or obj.size is None or obj.latent is None:
            raise ValueError(f"object {obj.id!r} has no box or no latent")
        yaw, ea, eb, h = upright_footprint(obj.pose, obj.size)
        if ea < eb:
            yaw, ea, eb = yaw + math.pi / 2, eb, ea
        square = abs(ea - eb) <= square_ratio * max(ea, eb, 1e-6)
        return SceneObject(
            id=str(obj.id), position=np.asarray(obj.pose.position, float), yaw=wrap_angle(yaw, math.pi),
            extent=np.array([ea, eb]), height=h, latent=np.asarray(obj.latent, np.float32).ravel(),
            yaw_period=0.0 if square else math.pi,
        )

    @staticmethod
    def from_state(obj: ObjectState, latent: np.ndarray) -> SceneObject:
        """From simulator ground truth (the oracle): true symmetry, given identity latent."""
        yaw, ea, eb, h = upright_footprint(obj.pose, obj.size)
        period = {Symmetry.NONE: TWO_PI, Symmetry.Z: 0.0, Symmetry.FULL: 0.0}[Symmetry(obj.symmetry)]
        return SceneObject(
            id=obj.name, position=np.asarray(obj.pose.position, float), yaw=yaw,
            extent=np.array([ea, eb]), height=h, latent=np.asarray(latent, np.float32).ravel(), yaw_period=period,
        )


@dataclass
class Observation:
    """One perception of the scene: the objects, and (when there is a camera) what was seen."""

    objects: list[SceneObject]
    frame: RGBDFrame | None = None
    scene: SceneEstimate | None = None
    stamp_ns: int = 0


@dataclass
class Goal:
    """A parsed goal scene: the objects where they should end up."""

    objects: list[SceneObject]
    source: str = ""
    observation: Observation | None = None


@dataclass(frozen=True)
class Match:
    """current object index -> goal object index, with its cost; ambiguous if a rival is close."""

    current: int
    goal: int
    cost: float
    ambiguous: bool = False
    margin: float = math.inf


@dataclass
class MatchResult:
    """The assignment of current objects to goal objects."""

    matches: list[Match]
    unmatched_current: list[int]
    unmatched_goal: list[int]
    rejected: list[Match] = field(default_factory=list)  # assigned by Hungarian but over max_cost
    cost: np.ndarray | None = None  # (n_current, n_goal)

    @property
    def ambiguous(self) -> list[Match]:
        return [m for m in self.matches if m.ambiguous]

    def goal_of(self, current: int) -> int | None:
        for m in self.matches:
            if m.current == current:
                return m.goal
        return None


class ActionKind(str, Enum):
    PLACE = "place"  # move an object to its goal
    BUFFER = "buffer"  # move a blocking object out of the way, to the table edge
    DONE = "done"  # every matched object is at its goal
    STUCK = "stuck"  # nothing more can be done


@dataclass(frozen=True)
class PickPlaceRequest:
    """What the robot is asked to do (mirrors workcell_msgs/PickPlace goal).

    pick_pose: upright box pose of the object now; object_size: (3,) box size in that frame;
    place_pose: target centre; only position xy and yaw are used by the driver.
    obstacles: (upright box pose, (3,) size) of every other perceived object: what the driver
    plans the motion around (it knows nothing else of the scene).
    """

    object_id: str
    pick_pose: Pose
    object_size: np.ndarray
    place_pose: Pose
    obstacles: tuple[tuple[Pose, np.ndarray], ...] = ()


@dataclass(frozen=True)
class PickPlaceOutcome:
    """What the robot reports (mirrors workcell_msgs/PickPlace result). failure: '' or a reason name."""

    success: bool
    failure: str = ""
    message: str = ""
    final_pose: Pose | None = None


@dataclass(frozen=True)
class Action:
    """One decision of the policy."""

    kind: ActionKind
    current: int = -1  # index into the observation's objects
    goal: int = -1  # index into the goal's objects (PLACE) or -1
    place_xy: np.ndarray | None = None
    place_yaw: float = 0.0
    reason: str = ""


@dataclass
class StepRecord:
    """One executed step of an episode, for feedback, logs and reports."""

    step: int
    action: Action
    object_id: str
    goal_id: str
    outcome: PickPlaceOutcome | None
    n_matched: int
    n_placed: int


@dataclass
class EpisodeResult:
    """How an episode ended.

    status: "done" (all matched objects placed), "stuck", "budget" (step budget ran out),
        or "failed" (perception failed and nothing was done).
    placed: goal ids perceived at their goal at the end; given_up: goal ids abandoned after retries.
    """

    status: str
    steps: list[StepRecord]
    final: Observation | None
    final_match: MatchResult | None
    placed: list[str] = field(default_factory=list)
    given_up: list[str] = field(default_factory=list)
    message: str = ""
