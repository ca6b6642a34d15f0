"""Top-down pick-and-place with the Panda: plan, approach, grasp, lift, move, place,
release, retreat.

The grasp is physical: the fingers close with a force limit on the object, and the grasp
counts as made only when both finger pads touch the object (pybullet contact points).
Then, to keep heavy or slippery objects from sliding during fast moves, a fixed
pybullet constraint between the hand and the object is added (the documented
"constraint after a verified finger contact"); it is removed on release. The fingers keep
squeezing while it exists, and a lost finger contact during the lift is reported as
``DROPPED``.
"""

from __future__ import annotations

from collections.abc import Callable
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


@dataclass
class PickPlaceConfig:
    """Motion parameters (metres, m/s, radians, physics steps).

    approach_height: pre-grasp height above the object top. lift_height: lift of the
    object bottom above the table while moving (at least carry_clearance above the top of
    every other object). travel_clearance: the empty hand travels this high above the
    tallest other object before descending onto the pre-grasp pose. plan_clearance: the
    planner refuses arm configurations (IK at waypoints of the motion) that come this close
    to another object (pybullet getClosestPoints on the real link geometry). grasp_depth: how far below the top the
    finger tips go (at most 60% of the height). speed/slow_speed: Cartesian speed in free
    space / near contact. control_every: physics steps per IK update (240 Hz / 2 = 120 Hz).
    place_clearance: height of the object bottom above the table at release.
    collision_force: contact normal force (N) between the robot or the held object and
    another object that aborts the motion. pos_tol/yaw_tol/upright_tol: success criteria.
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
    pos_tol: float = 0.02
    yaw_tol: float = float(np.deg2rad(10.0))
    upright_tol: float = float(np.deg2rad(10.0))
    table_margin: float = 0.05
    use_constraint: bool = True


@dataclass
class PickPlaceResult:
    """Outcome of one pick-and-place.

    success: the object ended within pos_tol and yaw_tol of the target and upright.
    failure/message: reason when it did not. final_pose: ground truth after settling.
    position_error (m, in the table plane) / yaw_error (rad, symmetry-aware) / tilt (rad).
    phases: the phases that ran. duration: simulated seconds. stage: which end a planning
    failure is about ("pick" or "place"; "" when the motion ran).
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


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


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


class _Executor:
    """Moves the grasp frame along straight lines with IK at the control rate."""

    def __init__(self, wc: Workcell, cfg: PickPlaceConfig, target_uid: int | None, on_step, should_abort=None) -> None:
        self.wc, self.cfg, self.c = wc, cfg, wc.client
        self.robot = wc.robot
        self.target_uid = target_uid
        self.on_step = on_step
        self.should_abort = should_abort
        p, _ = self.robot.link_pose(EE_LINK)
        self.pos = p
        self.yaw = 0.0
        self.check_collisions = True
        others = [b.uid for b in wc.bodies.values() if b.uid != target_uid]
        self.others = others

    def _collision(self) -> str | None:
        for uid in self.others:
            for cp in self.c.getContactPoints(bodyA=self.robot.uid, bodyB=uid):
                if cp[9] > self.cfg.collision_force:
                    link = self.c.getJointInfo(self.robot.uid, cp[3])[12].decode() if cp[3] >= 0 else "panda_link0"
                    return f"the arm ({link}) hit {self._name(uid)}"
            if self.target_uid is not None:
                for cp in self.c.getContactPoints(bodyA=self.target_uid, bodyB=uid):
                    if cp[9] > self.cfg.collision_force:
                        return f"the held object hit {self._name(uid)}"
        return None

    def _name(self, uid: int) -> str:
        for name, b in self.wc.bodies.items():
            if b.uid == uid:
                return name
        return f"body {uid}"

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


def _finger_contacts(wc: Workcell, uid: int) -> tuple[bool, bool]:
    c, r = wc.client, wc.robot
    return tuple(len(c.getContactPoints(bodyA=r.uid, bodyB=uid, linkIndexA=j)) > 0 for j in FINGER_JOINTS)


def _find_body(wc: Workcell, pose: Pose) -> str | None:
    best, name = 0.05, None
    for n, b in wc.bodies.items():
        p = np.array(wc.client.getBasePositionAndOrientation(b.uid)[0])
        d = float(np.linalg.norm(p - pose.position))
        if d < best:
            best, name = d, n
    return name


def pick_place(wc: Workcell, name: str | None, place_xy, place_yaw: float, *, pick_pose: Pose | None = None,
               size=None, feedback: Callable[[str, float], None] | None = None,
               on_step: Callable[[], None] | None = None, cfg: PickPlaceConfig | None = None,
               dry_run: bool = False, should_abort: Callable[[], bool] | None = None) -> PickPlaceResult:
    """Pick-and-place in the workcell (see the module docstring). Takes ``wc.lock``.

    ``dry_run``: only plan (object, free target, hand clearance, IK reachability) and
    return success=True with message "plan found" without moving anything.
    ``should_abort()`` is polled during the motion; when it returns True the object is
    released where it is, the arm retreats and the result is ABORTED."""
    cfg = cfg or getattr(wc, "pick_place_config", None) or PickPlaceConfig()
    with wc.lock:
        t0 = wc.sim_time
        phases: list[str] = []

        def phase(p: str) -> None:
            phases.append(p)
            if feedback is not None:
                feedback(p, PHASES.index(p) / len(PHASES))

        phase("plan")
        # --- which object ---------------------------------------------------------------
        if name:
            if name not in wc.bodies:
                return PickPlaceResult(False, FailureReason.INVALID_GOAL, f"no object {name!r} in the scene",
                                       object_name=name, phases=phases, stage="pick")
            obj = wc.object(name)
        else:
            if pick_pose is None or size is None:
                return PickPlaceResult(False, FailureReason.INVALID_GOAL, "give an object name or a pick pose and size",
                                       phases=phases)
            name = _find_body(wc, pick_pose) or ""
            obj = ObjectState(name, name, pick_pose, np.asarray(size, float), 0)
        uid = wc.bodies[name].uid if name in wc.bodies else None
        sym = wc.bodies[name].spec.symmetry if name in wc.bodies else Symmetry.NONE
        place_xy = np.asarray(place_xy, float)
        tx, ty = wc.cfg.table_size
        if not (abs(place_xy[0]) <= tx / 2 - cfg.table_margin and abs(place_xy[1]) <= ty / 2 - cfg.table_margin):
            return PickPlaceResult(False, FailureReason.INVALID_GOAL, f"place position {place_xy.round(3).tolist()} is off the table",
                                   object_name=name, phases=phases)
        up, close_dir, width, height = grasp_geometry(obj)
        if width > MAX_GRASP_WIDTH:
            return PickPlaceResult(False, FailureReason.INVALID_GOAL,
                                   f"{name or 'object'} is {width * 100:.1f} cm wide: too wide for the gripper "
                                   f"(at most {MAX_GRASP_WIDTH * 100:.1f} cm)", object_name=name, phases=phases,
                                   stage="pick")
        R0 = quaternion_to_matrix(obj.pose.quaternion)
        up_dir = R0[:, up] * np.sign(R0[2, up])
        yaw_now = yaw_of_quaternion(obj.pose.quaternion)
        delta = 0.0 if sym in (Symmetry.Z, Symmetry.FULL) else _wrap(float(place_yaw) - yaw_now)
        # the finger axis of hand yaw g is at angle g - pi/2 (mod pi)
        g0 = _wrap(close_dir + np.pi / 2)
        c = obj.pose.position
        top = c[2] + height / 2
        tip_z = max(top - min(cfg.grasp_depth, 0.6 * height), cfg.min_tip_height)
        grasp_p = np.array([c[0], c[1], tip_z])
        pre_p = np.array([c[0], c[1], top + cfg.approach_height])
        # carry height: the object bottom clears lift_height and every other object's top
        bottom0 = c[2] - height / 2
        tops = [o.pose.position[2] + 0.5 * float(np.max(np.abs(quaternion_to_matrix(o.pose.quaternion)[2, :]) * o.size))
                for o in wc.objects() if o.name != name]
        carry_bottom = max([cfg.lift_height] + [t + cfg.carry_clearance for t in tops])
        lift_z = tip_z + carry_bottom - bottom0
        lift_p = np.array([c[0], c[1], lift_z])
        drop_dz = c[2] - tip_z  # object centre above the finger tips
        place_c_z = height / 2 + cfg.place_clearance
        place_p = np.array([place_xy[0], place_xy[1], place_c_z - drop_dz])
        above_place = np.array([place_xy[0], place_xy[1], lift_z])
        retreat_p = place_p + [0.0, 0.0, cfg.approach_height + 0.02]
        # the others as (centre xy, footprint radius, top z)
        others = []
        for other in wc.objects():
            if other.name == name:
                continue
            Ro = quaternion_to_matrix(other.pose.quaternion)
            ext = np.abs(Ro) @ other.size  # world AABB extents (for the top)
            o_up = int(np.argmax(np.abs(Ro[2, :])))  # the body axis nearest world z
            foot = [float(other.size[i]) for i in range(3) if i != o_up]
            # footprint disc: half the footprint diagonal holds the object at any yaw, as the scene
            # builder spaces objects (a world-AABB radius refused targets in layouts it had built)
            others.append((other.pose.position[:2], 0.5 * float(np.hypot(*foot)), other.pose.position[2] + ext[2] / 2))
        # target must be free: no other object's footprint overlapping ours
        r_obj = 0.5 * float(np.hypot(*[obj.size[i] for i in range(3) if i != up]))
        for (o_xy, r_o, _), other in zip(others, [o for o in wc.objects() if o.name != name]):
            if float(np.hypot(*(o_xy - place_xy))) < r_obj + r_o:
                return PickPlaceResult(False, FailureReason.COLLISION, f"place target is occupied by {other.name}",
                                       object_name=name, phases=phases)
        # grasp yaw choices: the gripper is symmetric under a half turn; symmetric objects
        # may be grasped from any direction and put down at any yaw
        if sym in (Symmetry.Z, Symmetry.FULL):
            gs = [_wrap(g0 + k * np.pi / 8) for k in range(8)]
            ds = [0.0, np.pi / 4, -np.pi / 4, np.pi / 2, -np.pi / 2]
        else:
            gs = [g0, g0 + np.pi, g0 - np.pi]
            ds = [delta, delta - 2 * np.pi, delta + 2 * np.pi]
        place_tip = place_p[2]
        pick_ok = [g for g in gs if hand_clear(c[:2], g - np.pi / 2, tip_z, others)]
        if not pick_ok:
            return PickPlaceResult(False, FailureReason.COLLISION, f"no way to reach {name or 'the object'} from above without "
                                   "the hand touching a neighbour", object_name=name, phases=phases, stage="pick")
        cands = [(g, d) for g in pick_ok for d in ds if hand_clear(place_xy, g + d - np.pi / 2, place_tip, others)]
        if not cands:
            return PickPlaceResult(False, FailureReason.COLLISION, "place target is too close to another object for the hand",
                                   object_name=name, phases=phases)
        # reachability, preferring small wrist turns
        robot = wc.robot
        plan = None
        cands.sort(key=lambda gd: max(abs(gd[0]), abs(gd[0] + gd[1])) + 0.1 * abs(gd[1]))
        other_uids = [b.uid for b in wc.bodies.values() if b.uid != uid]
        blocked: list[str] = []

        def clear() -> bool:
            # the arm at this configuration (fingers open) keeps cfg.plan_clearance from every other object
            for ou in other_uids:
                if wc.client.getClosestPoints(robot.uid, ou, cfg.plan_clearance):
                    blocked.append(next(n for n, b in wc.bodies.items() if b.uid == ou))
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

        stages: list[str] = []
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
            return PickPlaceResult(False, FailureReason.COLLISION, f"every arm configuration that reaches {name or 'the object'} "
                                   f"and the target comes within {cfg.plan_clearance * 100:.0f} cm of {blocked[-1]}",
                                   object_name=name, phases=phases,
                                   stage="pick" if stages and all(st == "pick" for st in stages) else "place")
        if plan is None:
            return PickPlaceResult(False, FailureReason.UNREACHABLE, f"no arm configuration reaches {name or 'the object'} "
                                   f"and the target {place_xy.round(3).tolist()} from above", object_name=name, phases=phases)
        g, d = plan
        if dry_run:
            return PickPlaceResult(True, FailureReason.NONE, "plan found", object_name=name, phases=phases)
        ex = _Executor(wc, cfg, uid, on_step, should_abort)
        ex.yaw = g
        constraint = None
        failure = FailureReason.NONE
        message = "placed"
        try:
            phase("approach")
            robot.set_gripper(2 * FINGER_MAX)
            # travel above every other object, then come down onto the pre-grasp pose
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
            contacts = _finger_contacts(wc, uid) if uid is not None else (False, False)
            if not all(contacts) or robot.finger_width() < 0.003:
                raise _Abort(FailureReason.GRASP_MISSED,
                             f"fingers closed to {robot.finger_width() * 100:.1f} cm without holding {name or 'the object'} "
                             f"(contacts left/right: {contacts[0]}/{contacts[1]})")
            if cfg.use_constraint:
                hp, hq = wc.client.getLinkState(robot.uid, HAND_LINK)[:2]
                op, oq = wc.client.getBasePositionAndOrientation(uid)
                inv_p, inv_q = wc.client.invertTransform(hp, hq)
                rel_p, rel_q = wc.client.multiplyTransforms(inv_p, inv_q, op, oq)
                constraint = wc.client.createConstraint(robot.uid, HAND_LINK, uid, -1, wc.client.JOINT_FIXED, [0, 0, 0],
                                                        rel_p, [0, 0, 0], rel_q, [0, 0, 0, 1])
                wc.client.changeConstraint(constraint, maxForce=300)
            phase("lift")
            ex.check_collisions = True
            z_before = wc.object(name).pose.position[2]
            ex.move(lift_p, g, cfg.slow_speed)
            z_after = wc.object(name).pose.position[2]
            if z_after - z_before < 0.5 * cfg.lift_height or not any(_finger_contacts(wc, uid)):
                raise _Abort(FailureReason.DROPPED, f"{name} did not come up with the gripper (rose {100 * (z_after - z_before):.1f} cm)")
            phase("move")
            ex.move(above_place, g + d, cfg.speed)
            if not any(_finger_contacts(wc, uid)):
                raise _Abort(FailureReason.DROPPED, f"{name} slipped out of the fingers while moving")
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
        # --- outcome ------------------------------------------------------------------------
        if name not in wc.bodies:
            return PickPlaceResult(failure == FailureReason.NONE, failure, message, phases=phases, duration=wc.sim_time - t0)
        final = wc.object(name)
        pos_err = float(np.hypot(*(final.pose.position[:2] - place_xy)))
        R1 = quaternion_to_matrix(final.pose.quaternion)
        up_now = R1[:, up] * np.sign(R1[2, up])
        tilt = float(np.arccos(np.clip(up_now[2], -1, 1)))
        tilt_rel = float(np.arccos(np.clip(np.dot(up_now, [0, 0, 1]), -1, 1))) if up_dir[2] > 0.98 else tilt
        if sym in (Symmetry.Z, Symmetry.FULL):
            yaw_err = 0.0
        else:
            yaw_err = abs(_wrap(yaw_of_quaternion(final.pose.quaternion) - float(place_yaw)))
        if failure == FailureReason.NONE:
            bad = []
            if pos_err > cfg.pos_tol:
                bad.append(f"position error {pos_err * 100:.1f} cm")
            if yaw_err > cfg.yaw_tol:
                bad.append(f"yaw error {np.rad2deg(yaw_err):.1f} deg")
            if tilt_rel > cfg.upright_tol:
                bad.append(f"tilted {np.rad2deg(tilt_rel):.1f} deg")
            if bad:
                failure = FailureReason.DROPPED
                message = f"{name} was released but ended off target: " + ", ".join(bad)
            else:
                message = f"placed {name} {pos_err * 1000:.1f} mm and {np.rad2deg(yaw_err):.1f} deg from the target"
        return PickPlaceResult(failure == FailureReason.NONE, failure, message, final.pose, pos_err, yaw_err, tilt_rel,
                               name, phases, wc.sim_time - t0)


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
