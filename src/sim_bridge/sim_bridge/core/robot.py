"""The Franka Panda of pybullet_data (``franka_panda/panda.urdf``): joints, IK, gripper.

Joint indices of that URDF: 0-6 arm, 9-10 fingers (prismatic, 0-0.04 m each),
11 ``panda_grasptarget`` (a fixed frame between the finger tips, z along the fingers).
Used only through the BulletClient that the Workcell owns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ARM_JOINTS = list(range(7))
FINGER_JOINTS = [9, 10]
HAND_LINK = 8  # panda_hand (the finger base)
EE_LINK = 11  # panda_grasptarget: the grasp centre between the finger tips
NAMES = [f"panda_joint{i}" for i in range(1, 8)] + ["panda_finger_joint1", "panda_finger_joint2"]
HOME = np.array([0.0, -0.6, 0.0, -2.3, 0.0, 1.7, 0.785])
LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
MAX_FORCE = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
FINGER_MAX = 0.04


@dataclass
class PandaConfig:
    """Control parameters: joint position gains, gripper force (N), IK iterations."""

    position_gain: float = 0.05
    gripper_force: float = 40.0
    finger_friction: float = 1.5
    ik_iterations: int = 100
    ik_threshold: float = 1e-4


class Panda:
    """The arm in one pybullet client: reset, IK, joint position targets, gripper."""

    def __init__(self, client, base_position: np.ndarray, cfg: PandaConfig | None = None,
                 urdf: str = "franka_panda/panda.urdf") -> None:
        self.c = client
        self.cfg = cfg or PandaConfig()
        self.base_position = np.asarray(base_position, float)
        flags = client.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT if hasattr(client, "URDF_USE_SELF_COLLISION_EXCLUDE_PARENT") else 0
        self.uid = client.loadURDF(urdf, self.base_position.tolist(), [0, 0, 0, 1],
                                   useFixedBase=True, flags=flags)
        for j in FINGER_JOINTS:
            client.changeDynamics(self.uid, j, lateralFriction=self.cfg.finger_friction, spinningFriction=0.01,
                                  frictionAnchor=1)
        # the two fingers move together (as the real gripper's mechanics do)
        gear = client.createConstraint(self.uid, FINGER_JOINTS[0], self.uid, FINGER_JOINTS[1], client.JOINT_GEAR,
                                       [1, 0, 0], [0, 0, 0], [0, 0, 0])
        client.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=50)
        self.q_target = HOME.copy()
        self.width_target = 2 * FINGER_MAX
        self.reset(HOME)

    # --- state --------------------------------------------------------------------------
    def reset(self, q: np.ndarray, width: float = 2 * FINGER_MAX) -> None:
        for j, qj in zip(ARM_JOINTS, q):
            self.c.resetJointState(self.uid, j, float(qj))
        for j in FINGER_JOINTS:
            self.c.resetJointState(self.uid, j, width / 2.0)
        self.q_target = np.asarray(q, float).copy()
        self.width_target = width
        self.apply()

    def joint_positions(self) -> np.ndarray:
        return np.array([s[0] for s in self.c.getJointStates(self.uid, ARM_JOINTS + FINGER_JOINTS)])

    def joint_velocities(self) -> np.ndarray:
        return np.array([s[1] for s in self.c.getJointStates(self.uid, ARM_JOINTS + FINGER_JOINTS)])

    def joint_efforts(self) -> np.ndarray:
        return np.array([s[3] for s in self.c.getJointStates(self.uid, ARM_JOINTS + FINGER_JOINTS)])

    def arm_q(self) -> np.ndarray:
        return self.joint_positions()[:7]

    def finger_width(self) -> float:
        q = self.joint_positions()
        return float(q[7] + q[8])

    def link_pose(self, link: int = EE_LINK) -> tuple[np.ndarray, np.ndarray]:
        s = self.c.getLinkState(self.uid, link, computeForwardKinematics=True)
        return np.array(s[4]), np.array(s[5])

    # --- control ------------------------------------------------------------------------
    def apply(self) -> None:
        """Send the current joint and gripper targets to the motors."""
        self.c.setJointMotorControlArray(self.uid, ARM_JOINTS, self.c.POSITION_CONTROL, targetPositions=self.q_target.tolist(),
                                         forces=MAX_FORCE.tolist(), positionGains=[self.cfg.position_gain] * 7)
        w = float(np.clip(self.width_target / 2.0, 0.0, FINGER_MAX))
        self.c.setJointMotorControlArray(self.uid, FINGER_JOINTS, self.c.POSITION_CONTROL, targetPositions=[w, w],
                                         forces=[self.cfg.gripper_force] * 2, positionGains=[0.02, 0.02])

    def set_arm(self, q: np.ndarray) -> None:
        self.q_target = np.clip(np.asarray(q, float)[:7], LOWER, UPPER)
        self.apply()

    def set_gripper(self, width: float) -> None:
        self.width_target = float(np.clip(width, 0.0, 2 * FINGER_MAX))
        self.apply()

    def ik(self, position, quaternion, rest: np.ndarray | None = None) -> np.ndarray:
        """Joint angles (7,) that put the grasp frame at ``position``/``quaternion`` (world),
        from pybullet's damped-least-squares IK with joint limits and a rest posture."""
        rest = HOME if rest is None else rest
        q = self.c.calculateInverseKinematics(
            self.uid, EE_LINK, list(map(float, position)), list(map(float, quaternion)),
            lowerLimits=LOWER.tolist() + [0.0, 0.0], upperLimits=UPPER.tolist() + [0.04, 0.04],
            jointRanges=(UPPER - LOWER).tolist() + [0.04, 0.04], restPoses=list(rest) + [0.02, 0.02],
            maxNumIterations=self.cfg.ik_iterations, residualThreshold=self.cfg.ik_threshold)
        return np.clip(np.array(q[:7]), LOWER, UPPER)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grasp-frame pose at joint angles ``q`` (resets the joints temporarily)."""
        saved = self.joint_positions()
        vel = self.joint_velocities()
        for j, qj in zip(ARM_JOINTS, q):
            self.c.resetJointState(self.uid, j, float(qj))
        pose = self.link_pose()
        for k, j in enumerate(ARM_JOINTS + FINGER_JOINTS):
            self.c.resetJointState(self.uid, j, float(saved[k]), float(vel[k]))
        return pose

    def ik_checked(self, position, quaternion, rest: np.ndarray | None = None, tol: float = 0.005,
                   rot_tol: float = 0.05, check=None) -> np.ndarray | None:
        """IK whose forward kinematics is within ``tol`` metres and ``rot_tol`` rad of the
        target, or None (unreachable). Iterates IK from its own solution a few times.
        ``check()`` (optional) runs while the joints are at the solution (fingers open) and
        returns False to refuse it (e.g. a collision test with getClosestPoints)."""
        from workcell.geometry import geodesic_angle, quaternion_to_matrix

        saved = self.joint_positions()
        vel = self.joint_velocities()
        q = None
        ok = False
        try:
            for _ in range(4):
                q = self.ik(position, quaternion, rest)
                for j, qj in zip(ARM_JOINTS, q):
                    self.c.resetJointState(self.uid, j, float(qj))
                p, o = self.link_pose()
                err = np.linalg.norm(p - np.asarray(position))
                rerr = geodesic_angle(quaternion_to_matrix(o), quaternion_to_matrix(quaternion))
                if err < tol and rerr < rot_tol:
                    if check is not None:
                        for j in FINGER_JOINTS:
                            self.c.resetJointState(self.uid, j, FINGER_MAX)
                        self.c.performCollisionDetection()
                        ok = bool(check())
                    else:
                        ok = True
                    break
        finally:
            for k, j in enumerate(ARM_JOINTS + FINGER_JOINTS):
                self.c.resetJointState(self.uid, j, float(saved[k]), float(vel[k]))
        return q if ok else None


def low_poly_urdf(directory) -> str:
    """Write a copy of panda.urdf whose visual meshes are its collision meshes (3.5k instead
    of 115k triangles: 6-13 ms less CPU per moving 640x480 frame on llvmpipe, measured), return its path."""
    from pathlib import Path

    import pybullet_data

    root = Path(pybullet_data.getDataPath()) / "franka_panda"
    text = (root / "panda.urdf").read_text().replace("package://meshes/visual/", "package://meshes/collision/")
    text = text.replace("package://meshes/", str(root / "meshes") + "/")
    out = Path(directory) / "panda_low_poly.urdf"
    out.write_text(text)
    return str(out)
