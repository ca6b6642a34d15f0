"""Top-down pick-and-place with the Panda: plan, approach, grasp, lift, move, place,
release, retreat.

The action plans from its goal only, as the driver of a real arm would: the perceived box of
the object to pick (centre pose and size), the place pose, and the perceived boxes of the other
objects (``obstacles``; an empty list means none are known). The grasp comes from the box: the
fingers close across the narrower footprint side. A box looks the same after a half turn, so
both of its headings are candidates and the turn to the place yaw is the smaller one (modulo a
half turn); a near-square footprint (sides within ``square_ratio``, both narrow enough for the
gripper) may be grasped across either side and is turned modulo a quarter turn. Whether the
object is rotationally symmetric is not known to the action. Occupancy of the target, the
hand's room at both ends, the carry height and the arm's clearance (IK configurations tested
against collision boxes of the obstacles) are checked against the obstacles' boxes. During the
motion the robot senses: a contact force on the arm or on the held object stops it (before the
grasp, a contact within ``contact_margin`` of the perceived box of the object to pick is the
expected one), and the finger pads' contacts tell whether the gripper holds something.

The simulator uses the true bodies for physics only. The grasp is physical: the fingers close
with a force limit, and the grasp counts as made only when both finger pads touch one body
(pybullet contact points). Then, to keep heavy or slippery objects from sliding during fast
moves, a fixed pybullet constraint between the hand and that body is added (the documented
"constraint after a verified finger contact"); it is removed on release. The fingers keep
squeezing while it exists, and a lost finger contact during the lift is reported as
``DROPPED``. The result's errors (final pose, position and yaw error, tilt) are measured on the
held body, or on the body ``object_id`` names when the gripper held none: error reporting only.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np

from sim_bridge.core.catalogue import MAX_GRASP_WIDTH
from sim_bridge.core.robot import EE_LINK, FINGER_JOINTS, FINGER_MAX, HAND_LINK
from workcell.geometry import quaternion_to_matrix, yaw_of_quaternion
from workcell.records import ObjectState, Pose, Symmetry

if TYPE_CHECKING:
    from sim_bridge.core.workcell import Workcell

PHASES = ("plan", "approach", "grasp", "lift", "move", "place", "release", "retreat")


class FailureReason(IntEnum):
    """Why a pick-and-place failed (values = workcell_msgs/action/PickPlace FAILURE_*)."""

    NONE = 0
    UNREACHABLE = 1
    GRASP_MISSED = 2
    COLLISION = 3
    DROPPED = 4
    ABORTED = 5
    INVALID_GOAL = 6


@dataclass(frozen=True)
class Box:
    """A perceived object box in ``world``: centre pose, full size (3,) in its own frame, and a
    label for messages (may be empty)."""

    pose: Pose
    size: np.ndarray
    label: str = ""


def as_box(obj: object) -> Box:
    """A Box from a Box, a (pose, size) pair, or anything with ``pose`` and ``size`` (an
    ObjectState, the planner's SceneObject)."""
    if isinstance(obj, Box):
        return obj
    if isinstance(obj, tuple):
        pose, size = obj
        return Box(pose, np.asarray(size, float))
    label = getattr(obj, "name", "") or getattr(obj, "id", "")
    return Box(obj.pose, np.asarray(obj.size, float), str(label))  # type: ignore[attr-defined]


# collision boxes for the arm's clearance test, per size (1 mm steps, rounded up) and per Panda
# instance: a scene reset rebuilds the simulation (and the Panda), which frees them; pybullet's
# removeCollisionShape frees nothing. They belong to no body, so physics and rendering never see them.
_BOX_SHAPES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _box_shape(wc: Workcell, size: np.ndarray) -> int:
    half = tuple(float(h) for h in np.maximum(np.ceil(np.asarray(size, float) / 2 * 1000.0), 1.0) / 1000.0)
    shapes = _BOX_SHAPES.setdefault(wc.robot, {})
    if half not in shapes:
        shapes[half] = wc.client.createCollisionShape(wc.client.GEOM_BOX, halfExtents=list(half))
    return shapes[half]


def _box_label(b: Box) -> str:
    return b.label or f"the object at ({b.pose.position[0]:.2f}, {b.pose.position[1]:.2f})"


@dataclass
class PickPlaceConfig:
    """Motion parameters (metres, m/s, radians, physics steps).

    approach_height: pre-grasp height above the object top. lift_height: lift of the
    object bottom above the table while moving (at least carry_clearance above the top of
    every obstacle). travel_clearance: the empty hand travels this high above the tallest
    obstacle before descending onto the pre-grasp pose. plan_clearance: the planner refuses arm
    configurations (IK at waypoints of the motion) that come this close to an obstacle
    (pybullet getClosestPoints of the arm's links against a collision box of each obstacle's
    perceived box). grasp_depth: how far below the top the finger tips go (at most 60% of the
    height). speed/slow_speed: Cartesian speed in free space / near contact. control_every:
    physics steps per IK update (240 Hz / 2 = 120 Hz). place_clearance: height of the object
    bottom above the table at release. collision_force: contact normal force (N) on the robot
    or the held object (from anything but the table) that aborts the motion; before the grasp,
    contacts within contact_margin of the perceived box of the object to pick are expected.
    square_ratio: a footprint whose sides differ by at most this fraction of the longer one is
    near-square (grasped across either side, turned modulo a quarter turn).
    pos_tol/yaw_tol/upright_tol: success criteria.
    """

    approach_height: float = 0.10
    lift_height: float = 0.12
    carry_clearance: float = 0.03
    travel_clearance: float = 0.15
    plan_clearance: float = 0.01
    grasp_depth: float = 0.035
    min_tip_height: float = 0.012
    speed: float = 0.35
    slow_speed: float = 0.12
    control_every: int = 2
    grasp_steps: int = 120
    place_clearance: float = 0.004
    settle_steps: int = 120
    collision_force: float = 3.0
    contact_margin: float = 0.03
    square_ratio: float = 0.2
    pos_tol: float = 0.02
    yaw_tol: float = float(np.deg2rad(10.0))
    upright_tol: float = float(np.deg2rad(10.0))
    table_margin: float = 0.05
    use_constraint: bool = True


@dataclass
class PickPlaceResult:
    """Outcome of one pick-and-place.

    success: the object ended within pos_tol and yaw_tol of the target and upright.
    failure/message: reason when it did not. final_pose: the held body's pose after settling
    (simulator ground truth, for reporting). position_error (m, in the table plane) /
    yaw_error (rad, modulo the half turn the action cannot tell apart, a quarter turn for a
    near-square footprint; 0 for a body symmetric about z) / tilt (rad): measured on that body.
    object_name: the body measured (else the goal's object_id). phases: the phases that ran.
    duration: simulated seconds. stage: which end a planning failure is about ("pick" or
    "place"; "" when the motion ran).
    """

    success: bool
    failure: FailureReason
    message: str
    final_pose: Pose | None = None
    position_error: float = float("nan")
    yaw_error: float = float("nan")
    tilt: float = float("nan")
    object_name: str = ""
    phases: list[str] = field(default_factory=list)
    duration: float = 0.0
    stage: str = ""  # for planning failures: "pick" (the object cannot be taken) or "place"


class _Abort(Exception):
    def __init__(self, reason: FailureReason, message: str) -> None:
        super().__init__(message)
        self.reason = reason
        self.message = message


def _wrap(a: float, period: float = 2 * np.pi) -> float:
    """``a`` wrapped into [-period/2, period/2)."""
    return float((a + period / 2) % period - period / 2)


def _down(yaw: float) -> np.ndarray:
    """Grasp-frame quaternion pointing the fingers down with hand yaw ``yaw``."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_euler("ZX", [yaw, np.pi]).as_quat()
    return q


def grasp_geometry(obj: ObjectState) -> tuple[int, float, float, float]:
    """(up axis index, closing direction angle in world, grasp width, height) of a box.

    The up axis is the object axis closest to world z; the fingers close along the
    narrower of the other two."""
    R = quaternion_to_matrix(obj.pose.quaternion)
    up = int(np.argmax(np.abs(R[2, :])))
    others = [i for i in range(3) if i != up]
    a, b = sorted(others, key=lambda i: obj.size[i])
    d = R[:2, a]
    return up, float(np.arctan2(d[1], d[0])), float(obj.size[a]), float(obj.size[up])


def _body_name(wc: Workcell, uid: int) -> str:
    # error reporting only: the simulator's name of a body, for messages and the result
    for name, b in wc.bodies.items():
        if b.uid == uid:
            return name
    return f"body {uid}"


class _Executor:
    """Moves the grasp frame along straight lines with IK at the control rate, and stops on what
    the robot senses: a contact force above ``collision_force`` on the arm or on the held object."""

    def __init__(self, wc: Workcell, cfg: PickPlaceConfig, target: Box, on_step, should_abort=None) -> None:
        self.wc, self.cfg, self.c = wc, cfg, wc.client
        self.robot = wc.robot
        self.on_step = on_step
        self.should_abort = should_abort
        p, _ = self.robot.link_pose(EE_LINK)
        self.pos = p
        self.yaw = 0.0
        self.check_collisions = True
        # the workcell's fixed geometry (the robot itself, the table, the floor): touching it is no collision
        self.static = {self.robot.uid, wc.table_uid, wc.floor_uid}
        self.target = target
        self._target_R = quaternion_to_matrix(target.pose.quaternion)
        self.held: int | None = None  # physics: the body both finger pads touch, once grasped

    def _expected(self, point) -> bool:
        """Whether a contact point lies within contact_margin of the perceived box of the object to pick."""
        local = self._target_R.T @ (np.asarray(point, float) - self.target.pose.position)
        return bool(np.all(np.abs(local) <= np.asarray(self.target.size) / 2 + self.cfg.contact_margin))

    def _collision(self) -> str | None:
        c, rid, force = self.c, self.robot.uid, self.cfg.collision_force
        for cp in c.getContactPoints(bodyA=rid):  # sensing: contact forces on the arm
            if cp[2] in self.static or cp[2] == self.held or cp[9] <= force:
                continue
            if self.held is None and self._expected(cp[5]):
                continue  # the fingers meeting the object they are about to grasp
            link = c.getJointInfo(rid, cp[3])[12].decode() if cp[3] >= 0 else "panda_link0"
            return f"the arm ({link}) hit {_body_name(self.wc, cp[2])}"
        if self.held is not None:
            for cp in c.getContactPoints(bodyA=self.held):  # sensing: forces on the held object (wrist)
                if cp[2] not in self.static and cp[9] > force:
                    return f"the held object hit {_body_name(self.wc, cp[2])}"
        return None

    def step(self, n: int) -> None:
        for _ in range(n):
            self.c.stepSimulation()
            self.wc.steps += 1
            if self.on_step is not None:
                self.on_step()
        if self.should_abort is not None and self.should_abort():
            self.should_abort = None  # abort once; the recovery motion runs to its end
            raise _Abort(FailureReason.ABORTED, "aborted on request")

    def move(self, pos, yaw: float, speed: float, check: bool = True, hold_steps: int = 60) -> None:
        pos = np.asarray(pos, float)
        dist = float(np.linalg.norm(pos - self.pos))
        rot = abs(yaw - self.yaw) * 0.08  # 1 rad of wrist turn ~ 8 cm of travel time
        dt = self.wc.cfg.time_step * self.cfg.control_every
        n = max(1, int(np.ceil(max(dist, rot) / (speed * dt))))
        start, yaw0 = self.pos.copy(), self.yaw
        for i in range(1, n + 1):
            s = i / n
            s = 3 * s * s - 2 * s * s * s  # smooth start and stop
            p = start + s * (pos - start)
            y = yaw0 + s * (yaw - yaw0)
            self.robot.set_arm(self.robot.ik(p, _down(y), rest=self.robot.arm_q()))
            self.step(self.cfg.control_every)
            if check and self.check_collisions:
                hit = self._collision()
                if hit:
                    raise _Abort(FailureReason.COLLISION, hit)
        self.pos, self.yaw = pos, yaw
        for _ in range(hold_steps // self.cfg.control_every):
            self.robot.set_arm(self.robot.ik(pos, _down(yaw), rest=self.robot.arm_q()))
            self.step(self.cfg.control_every)
            p, _ = self.robot.link_pose(EE_LINK)
            if np.linalg.norm(p - pos) < 0.002:
                break


# Panda hand footprint in the grasp frame (measured from the URDF's link AABBs):
# open fingers span +-0.06 m along the finger axis and +-0.015 m across, from the tips up
# 0.05 m; the hand body spans +-0.11 m x +-0.04 m from 0.047 m above the tips.
FINGERS_HALF = (0.06, 0.015)
HAND_HALF = (0.11, 0.04)
HAND_ABOVE_TIPS = 0.047


def hand_clear(xy, finger_angle: float, tip_z: float, others: list[tuple[np.ndarray, float, float]],
               margin: float = 0.008) -> bool:
    """Whether the open gripper at ``xy`` with fingers along ``finger_angle``, tips at
    ``tip_z``, misses every other object ((centre xy, footprint radius, top z) each)."""
    u = np.array([np.cos(finger_angle), np.sin(finger_angle)])
    v = np.array([-u[1], u[0]])
    for o_xy, r_o, top in others:
        d = np.asarray(o_xy) - np.asarray(xy)
        a, b = abs(float(d @ u)), abs(float(d @ v))
        if top > tip_z and a < FINGERS_HALF[0] + r_o + margin and b < FINGERS_HALF[1] + r_o + margin:
            return False
        if top > tip_z + HAND_ABOVE_TIPS and a < HAND_HALF[0] + r_o + margin and b < HAND_HALF[1] + r_o + margin:
            return False
    return True


def _finger_touches(wc: Workcell) -> tuple[dict[int, float], dict[int, float]]:
    """Per finger pad, the bodies it touches (not the table) with the summed normal force on each:
    the gripper's contact sensing (the body ids are the simulator's, used for physics only)."""
    c, r = wc.client, wc.robot
    static = {r.uid, wc.table_uid, wc.floor_uid}
    out: list[dict[int, float]] = []
    for j in FINGER_JOINTS:
        touched: dict[int, float] = {}
        for cp in c.getContactPoints(bodyA=r.uid, linkIndexA=j):
            if cp[2] not in static:
                touched[cp[2]] = touched.get(cp[2], 0.0) + float(cp[9])
        out.append(touched)
    return out[0], out[1]


def _holding(wc: Workcell, uid: int) -> bool:
    """Whether a finger pad still touches the held body."""
    return any(uid in t for t in _finger_touches(wc))


def ground_truth_request(wc: Workcell, name: str) -> tuple[Pose, np.ndarray, list[Box]]:
    """The goal that a caller with the simulator's ground truth as its perception (the scripted
    oracle of benchmarks, demos and tests) sends for object ``name``: its true box, and the true
    boxes of the other objects as the obstacles. ``pick_place`` itself reads only the goal."""
    objs = wc.objects()  # the oracle caller's perception, not the action's
    me = next(o for o in objs if o.name == name)
    return me.pose, me.size.copy(), [Box(o.pose, o.size.copy(), o.name) for o in objs if o.name != name]


def pick_place_object(wc: Workcell, name: str, place_xy, place_yaw: float, *, obstacles: Iterable | None = None,
                      **kw) -> PickPlaceResult:
    """``pick_place`` of the simulator's object ``name`` with the goal its ground truth gives
    (``ground_truth_request``; ``obstacles``, when given, replaces the true ones). ``kw`` as for
    ``pick_place``."""
    with wc.lock:
        if name not in wc.bodies:
            return PickPlaceResult(False, FailureReason.INVALID_GOAL, f"no object {name!r} in the scene",
                                   object_name=name, phases=["plan"], stage="pick")
        pose, size, boxes = ground_truth_request(wc, name)
        return pick_place(wc, name, place_xy, place_yaw, pick_pose=pose, size=size,
                          obstacles=boxes if obstacles is None else obstacles, **kw)


def pick_place(wc: Workcell, object_id: str | None, place_xy, place_yaw: float, *, pick_pose: Pose | None = None,
               size=None, obstacles: Iterable = (), feedback: Callable[[str, float], None] | None = None,
               on_step: Callable[[], None] | None = None, cfg: PickPlaceConfig | None = None,
               dry_run: bool = False, should_abort: Callable[[], bool] | None = None) -> PickPlaceResult:
    """The PickPlace action in the workcell (see the module docstring): pick the object whose
    perceived box is ``pick_pose`` (centre, world) and ``size`` (full, in its own frame), and put
    its centre at ``place_xy`` with yaw ``place_yaw`` (modulo a half turn), planning around the
    perceived ``obstacles`` (the other objects' boxes: see ``as_box``; empty: none known).
    ``object_id`` names the object in messages; the simulator measures the result on the body it
    names when the gripper held none. Takes ``wc.lock``.

    ``dry_run``: only plan (free target, hand clearance, IK reachability with arm clearance) and
    return success=True with message "plan found" without moving anything.
    ``should_abort()`` is polled during the motion; when it returns True the object is
    released where it is, the arm retreats and the result is ABORTED."""
    cfg = cfg or getattr(wc, "pick_place_config", None) or PickPlaceConfig()
    object_id = object_id or ""
    label = object_id or "the object"
    with wc.lock:
        t0 = wc.sim_time
        phases: list[str] = []

        def phase(p: str) -> None:
            phases.append(p)
            if feedback is not None:
                feedback(p, PHASES.index(p) / len(PHASES))

        def refuse(reason: FailureReason, message: str, stage: str = "") -> PickPlaceResult:
            return PickPlaceResult(False, reason, message, object_name=object_id, phases=phases, stage=stage)

        phase("plan")
        # --- the goal ---------------------------------------------------------------------------
        if pick_pose is None or size is None:
            return refuse(FailureReason.INVALID_GOAL, "the goal needs the pick pose and the size of the object", "pick")
        size = np.asarray(size, float).reshape(-1)
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            return refuse(FailureReason.INVALID_GOAL, "the object size must be three positive lengths (m), got "
                          f"{np.round(size, 4).tolist()}", "pick")
        boxes = [as_box(o) for o in obstacles]
        if any(not (np.all(np.isfinite(b.size)) and np.all(np.isfinite(b.pose.position))) for b in boxes):
            return refuse(FailureReason.INVALID_GOAL, "an obstacle box is not finite")
        obj = ObjectState(object_id, object_id, pick_pose, size, 0)
        place_xy = np.asarray(place_xy, float)
        tx, ty = wc.cfg.table_size
        if not (abs(place_xy[0]) <= tx / 2 - cfg.table_margin and abs(place_xy[1]) <= ty / 2 - cfg.table_margin):
            return refuse(FailureReason.INVALID_GOAL, f"place position {place_xy.round(3).tolist()} is off the table")
        up, close_dir, width, height = grasp_geometry(obj)
        if width > MAX_GRASP_WIDTH:
            return refuse(FailureReason.INVALID_GOAL, f"{label} is {width * 100:.1f} cm wide: too wide for the gripper "
                          f"(at most {MAX_GRASP_WIDTH * 100:.1f} cm)", "pick")
        # --- grasp and turn, from the box alone -----------------------------------------------------
        # a box's two headings (yaw, yaw + pi) look alike: the turn is taken modulo a half turn; a
        # near-square footprint that fits the gripper either way may be grasped across either side
        # and is turned modulo a quarter turn. The finger axis of hand yaw g is at angle g - pi/2 (mod pi).
        side_a, side_b = sorted(float(size[i]) for i in range(3) if i != up)
        square = side_b - side_a <= cfg.square_ratio * side_b and side_b <= MAX_GRASP_WIDTH
        period = np.pi / 2 if square else np.pi
        yaw_now = yaw_of_quaternion(pick_pose.quaternion)
        delta = _wrap(float(place_yaw) - yaw_now, period)
        g0 = _wrap(close_dir + np.pi / 2)
        n_turns = int(round(np.pi / period))
        gs = [g0 + k * period for k in range(-n_turns, n_turns + 1)]
        ds = [delta + k * period for k in range(-n_turns, n_turns + 1)]
        c = np.asarray(pick_pose.position, float)
        top = c[2] + height / 2
        tip_z = max(top - min(cfg.grasp_depth, 0.6 * height), cfg.min_tip_height)
        grasp_p = np.array([c[0], c[1], tip_z])
        pre_p = np.array([c[0], c[1], top + cfg.approach_height])
        # the obstacles as (centre xy, footprint radius, top z)
        others = []
        for b in boxes:
            Ro = quaternion_to_matrix(b.pose.quaternion)
            ext = np.abs(Ro) @ b.size  # world AABB extents (for the top)
            o_up = int(np.argmax(np.abs(Ro[2, :])))  # the box axis nearest world z
            foot = [float(b.size[i]) for i in range(3) if i != o_up]
            # footprint disc: half the footprint diagonal holds the object at any yaw, as the scene
            # builder spaces objects (a world-AABB radius refused targets in layouts it had built)
            others.append((np.asarray(b.pose.position[:2], float), 0.5 * float(np.hypot(*foot)),
                           float(b.pose.position[2] + ext[2] / 2)))
        # carry height: the object bottom clears lift_height and every obstacle's top
        bottom0 = c[2] - height / 2
        carry_bottom = max([cfg.lift_height] + [t + cfg.carry_clearance for _, _, t in others])
        lift_z = tip_z + carry_bottom - bottom0
        lift_p = np.array([c[0], c[1], lift_z])
        drop_dz = c[2] - tip_z  # object centre above the finger tips
        place_c_z = height / 2 + cfg.place_clearance
        place_p = np.array([place_xy[0], place_xy[1], place_c_z - drop_dz])
        above_place = np.array([place_xy[0], place_xy[1], lift_z])
        retreat_p = place_p + [0.0, 0.0, cfg.approach_height + 0.02]
        # the target must be free: no obstacle's footprint overlapping ours
        r_obj = 0.5 * float(np.hypot(side_a, side_b))
        for (o_xy, r_o, _), b in zip(others, boxes):
            if float(np.hypot(*(o_xy - place_xy))) < r_obj + r_o:
                return refuse(FailureReason.COLLISION, f"place target is occupied by {_box_label(b)}")
        place_tip = place_p[2]
        pick_ok = [g for g in gs if hand_clear(c[:2], g - np.pi / 2, tip_z, others)]
        if not pick_ok:
            return refuse(FailureReason.COLLISION, f"no way to reach {label} from above without the hand touching "
                          "a neighbour", "pick")
        cands = [(g, d) for g in pick_ok for d in ds if hand_clear(place_xy, g + d - np.pi / 2, place_tip, others)]
        if not cands:
            return refuse(FailureReason.COLLISION, "place target is too close to another object for the hand")
        # reachability, preferring small wrist turns; the arm keeps plan_clearance from every obstacle box
        robot = wc.robot
        plan = None
        cands.sort(key=lambda gd: max(abs(gd[0]), abs(gd[0] + gd[1])) + 0.1 * abs(gd[1]))
        blocked: list[str] = []
        stages: list[str] = []
        shapes = [_box_shape(wc, b.size) for b in boxes]

        def clear() -> bool:
            # the arm at this configuration (fingers open) against a collision box of each obstacle
            for shape, b in zip(shapes, boxes):
                if wc.client.getClosestPoints(robot.uid, -1, cfg.plan_clearance, collisionShapeB=shape,
                                              collisionShapePositionB=np.asarray(b.pose.position, float).tolist(),
                                              collisionShapeOrientationB=np.asarray(b.pose.quaternion, float).tolist()):
                    blocked.append(_box_label(b))
                    return False
            return True

        def waypoints(g: float, d: float):
            for s in (0.0, 0.5, 1.0):  # the vertical descent onto the object
                yield pre_p + s * (grasp_p - pre_p), g, "pick"
            yield lift_p, g, "pick"
            for s in (0.33, 0.66, 1.0):  # the carry, turning the wrist
                yield lift_p + s * (above_place - lift_p), g + s * d, "place"
            for s in (0.5, 1.0):  # the descent onto the target
                yield above_place + s * (place_p - above_place), g + d, "place"

        for g, d in cands[:6]:
            for p, y, stage in waypoints(g, d):
                n_blocked = len(blocked)
                if robot.ik_checked(p, _down(y), check=clear) is None:
                    if len(blocked) > n_blocked:
                        stages.append(stage)
                    break
            else:
                plan = (g, d)
                break
        if plan is None and blocked:
            return refuse(FailureReason.COLLISION, f"every arm configuration that reaches {label} and the target comes "
                          f"within {cfg.plan_clearance * 100:.0f} cm of {blocked[-1]}",
                          "pick" if stages and all(st == "pick" for st in stages) else "place")
        if plan is None:
            return refuse(FailureReason.UNREACHABLE, f"no arm configuration reaches {label} and the target "
                          f"{place_xy.round(3).tolist()} from above")
        g, d = plan
        if dry_run:
            return PickPlaceResult(True, FailureReason.NONE, "plan found", object_name=object_id, phases=phases)
        # --- the motion ---------------------------------------------------------------------------
        ex = _Executor(wc, cfg, Box(pick_pose, size, object_id), on_step, should_abort)
        ex.yaw = g
        constraint = None
        held: int | None = None
        grasp_pose: Pose | None = None
        failure = FailureReason.NONE
        message = "placed"
        try:
            phase("approach")
            robot.set_gripper(2 * FINGER_MAX)
            # travel above every obstacle, then come down onto the pre-grasp pose
            safe_z = max(ex.pos[2], pre_p[2], max([t + cfg.travel_clearance for _, _, t in others], default=0.0))
            ex.move([ex.pos[0], ex.pos[1], safe_z], g, cfg.speed, check=False, hold_steps=0)
            ex.move([pre_p[0], pre_p[1], safe_z], g, cfg.speed, check=False, hold_steps=0)
            ex.move(pre_p, g, cfg.speed)
            ex.move(grasp_p, g, cfg.slow_speed)
            phase("grasp")
            robot.set_gripper(0.0)
            last = robot.finger_width()
            for _ in range(cfg.grasp_steps // 10):
                ex.step(10)
                w = robot.finger_width()
                if abs(w - last) < 2e-4:
                    break
                last = w
            left, right = _finger_touches(wc)
            both = set(left) & set(right)
            if not both or robot.finger_width() < 0.003:
                raise _Abort(FailureReason.GRASP_MISSED,
                             f"fingers closed to {robot.finger_width() * 100:.1f} cm without holding {label} "
                             f"(contacts left/right: {bool(left)}/{bool(right)})")
            held = max(both, key=lambda u: left[u] + right[u])  # physics: the body both finger pads touch
            ex.held = held
            # physics (the constraint), and error reporting: the held body's pose at the grasp
            op, oq = wc.client.getBasePositionAndOrientation(held)
            grasp_pose = Pose(np.array(op), np.array(oq))
            if cfg.use_constraint:  # physics: the constraint after a verified finger contact
                hp, hq = wc.client.getLinkState(robot.uid, HAND_LINK)[:2]
                inv_p, inv_q = wc.client.invertTransform(hp, hq)
                rel_p, rel_q = wc.client.multiplyTransforms(inv_p, inv_q, op, oq)
                constraint = wc.client.createConstraint(robot.uid, HAND_LINK, held, -1, wc.client.JOINT_FIXED,
                                                        [0, 0, 0], rel_p, [0, 0, 0], rel_q, [0, 0, 0, 1])
                wc.client.changeConstraint(constraint, maxForce=300)
            phase("lift")
            ex.check_collisions = True
            ex.move(lift_p, g, cfg.slow_speed)
            if not _holding(wc, held) or robot.finger_width() < 0.003:
                raise _Abort(FailureReason.DROPPED,
                             f"{label} did not come up with the gripper (the finger pads lost it)")
            phase("move")
            ex.move(above_place, g + d, cfg.speed)
            if not _holding(wc, held):
                raise _Abort(FailureReason.DROPPED, f"{label} slipped out of the fingers while moving")
            phase("place")
            ex.move(place_p, g + d, cfg.slow_speed)
            phase("release")
            if constraint is not None:
                wc.client.removeConstraint(constraint)
                constraint = None
            robot.set_gripper(2 * FINGER_MAX)
            ex.step(60)
            phase("retreat")
            ex.check_collisions = False
            ex.move(retreat_p, g + d, cfg.speed, check=False, hold_steps=0)
        except _Abort as exc:
            failure, message = exc.reason, f"{exc.message} (during {phases[-1]})"
            if constraint is not None:
                wc.client.removeConstraint(constraint)
                constraint = None
            robot.set_gripper(2 * FINGER_MAX)
            ex.step(60)
            p, _ = robot.link_pose(EE_LINK)
            ex.pos = p
            ex.check_collisions = False
            try:
                ex.move(p + [0.0, 0.0, 0.08], ex.yaw, cfg.speed, check=False, hold_steps=0)
            except _Abort:
                pass
        ex.step(cfg.settle_steps)
        # --- outcome: measured on the held body (else the one object_id names); error reporting only ---
        duration = wc.sim_time - t0
        # error reporting only: the body measured
        uid = held if held is not None else (wc.bodies[object_id].uid if object_id in wc.bodies else None)
        if uid is None:
            return PickPlaceResult(failure == FailureReason.NONE, failure, message, object_name=object_id,
                                   phases=phases, duration=duration)
        name = _body_name(wc, uid)
        fp, fq = wc.client.getBasePositionAndOrientation(uid)  # error reporting only
        final = Pose(np.array(fp), np.array(fq))
        pos_err = float(np.hypot(*(final.position[:2] - place_xy)))
        if grasp_pose is None:  # nothing was held: where the named body is, no yaw or tilt
            return PickPlaceResult(False, failure, message, final, pos_err, object_name=name, phases=phases,
                                   duration=duration)
        R_grasp, R1 = quaternion_to_matrix(grasp_pose.quaternion), quaternion_to_matrix(final.quaternion)
        b_up = int(np.argmax(np.abs(R_grasp[2, :])))  # the body axis that was up at the grasp
        up_now = R1[:, b_up] * np.sign(R1[2, b_up])
        tilt = float(np.arccos(np.clip(up_now[2], -1, 1)))
        if wc.bodies[name].spec.symmetry in (Symmetry.Z, Symmetry.FULL):  # error reporting only
            yaw_err = 0.0
        else:
            # the body's heading that the perceived box's first side stood for: the nearest quarter turn
            offset = np.pi / 2 * round((yaw_of_quaternion(grasp_pose.quaternion) - yaw_now) / (np.pi / 2))
            yaw_err = abs(_wrap(yaw_of_quaternion(final.quaternion) - offset - float(place_yaw), period))
        if failure == FailureReason.NONE:
            bad = []
            if pos_err > cfg.pos_tol:
                bad.append(f"position error {pos_err * 100:.1f} cm")
            if yaw_err > cfg.yaw_tol:
                bad.append(f"yaw error {np.rad2deg(yaw_err):.1f} deg")
            if tilt > cfg.upright_tol:
                bad.append(f"tilted {np.rad2deg(tilt):.1f} deg")
            if bad:
                failure = FailureReason.DROPPED
                message = f"{name} was released but ended off target: " + ", ".join(bad)
            else:
                message = f"placed {name} {pos_err * 1000:.1f} mm and {np.rad2deg(yaw_err):.1f} deg from the target"
        return PickPlaceResult(failure == FailureReason.NONE, failure, message, final, pos_err, yaw_err, tilt,
                               name, phases, duration)


def go_home(wc: Workcell, lift_z: float = 0.40, steps: int = 360, on_step: Callable[[], None] | None = None) -> None:
    """Bring the arm back to its home pose, out of the stand camera's view: straight up to ``lift_z``
    (Cartesian, IK), then joint-interpolated to HOME over about ``steps`` physics steps, by joint
    targets and physics (a direct joint jump would sweep the arm through the objects). Takes ``wc.lock``.
    A perception that looks right after a pick-and-place would otherwise see the arm above the
    placed object (and take it for one). ``on_step`` runs after every physics step (a node's camera)."""
    from sim_bridge.core.robot import HOME

    robot = wc.robot
    with wc.lock:
        p, q = robot.link_pose()
        if p[2] < lift_z:
            for z in np.linspace(p[2], lift_z, 12)[1:]:
                robot.set_arm(robot.ik([p[0], p[1], z], q, rest=robot.arm_q()))
                wc.step(8, on_step)
        q0 = robot.arm_q()
        n = max(steps // 8, 1)
        for k in range(1, n + 1):
            robot.set_arm(q0 + (HOME - q0) * (k / n))
            wc.step(8, on_step)
        wc.step(60, on_step)
