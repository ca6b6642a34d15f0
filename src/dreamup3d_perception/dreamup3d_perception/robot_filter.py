"""The robot's own body in a frame: the points that lie on its links, posed by forward kinematics of its URDF.

This is the robot's proprioception, not ground truth: the joint state (``/joint_states`` on the live robot) and
the base's pose (its static TF, ``world <- panda_link0``) are what the robot knows of itself. The links'
collision meshes are sampled once (surface points in each link's frame); a frame's point belongs to the robot
when it lies within a margin of those samples, posed by the joint state.

    state = RobotState(joint_positions=q, T_world_base=T)     # q: panda_joint1..7, panda_finger_joint1..2
    on_robot = panda().near(points_world, state, margin_m=0.02)
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from workcell.constants import PANDA_JOINTS
from workcell.errors import InputError
from workcell.records import RobotState

__all__ = ["PANDA_JOINTS", "RobotModel", "RobotState", "panda"]


def _origin(el: ET.Element | None) -> np.ndarray:
    T = np.eye(4)
    if el is not None:
        T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in el.get("rpy", "0 0 0").split()]).as_matrix()
        T[:3, 3] = [float(v) for v in el.get("xyz", "0 0 0").split()]
    return T


@dataclass
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    T: np.ndarray
    axis: np.ndarray


class RobotModel:
    """A URDF's kinematic tree and its links' collision surfaces (sampled), for self-filtering."""

    def __init__(self, urdf: str | Path, joint_names: tuple[str, ...], samples_per_link: int = 1500, seed: int = 0):
        import trimesh

        urdf = Path(urdf)
        root = ET.parse(urdf).getroot()
        self.joint_names = joint_names
        self.joints: list[_Joint] = []
        for j in root.findall("joint"):
            axis = j.find("axis")
            self.joints.append(
                _Joint(
                    j.get("name"),
                    j.get("type"),
                    j.find("parent").get("link"),
                    j.find("child").get("link"),
                    _origin(j.find("origin")),
                    np.array([float(v) for v in (axis.get("xyz") if axis is not None else "1 0 0").split()]),
                )
            )
        children = {j.child for j in self.joints}
        self.root = next(link.get("name") for link in root.findall("link") if link.get("name") not in children)
        rng = np.random.default_rng(seed)
        self.samples: dict[str, np.ndarray] = {}
        for link in root.findall("link"):
            pts = []
            for col in link.findall("collision"):
                mesh = col.find("geometry/mesh")
                if mesh is None:
                    continue
                path = urdf.parent / mesh.get("filename").replace("package://", "")
                m = trimesh.load(path, force="mesh")
                scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
                p, _ = trimesh.sample.sample_surface(m, samples_per_link, seed=int(rng.integers(1 << 31)))
                T = _origin(col.find("origin"))
                pts.append((p * scale) @ T[:3, :3].T + T[:3, 3])
            if pts:
                self.samples[link.get("name")] = np.concatenate(pts).astype(np.float64)

    def link_poses(self, state: RobotState) -> dict[str, np.ndarray]:
        """world <- link (4, 4) of every link reachable from the root."""
        q = np.asarray(state.joint_positions, float).reshape(-1)
        if len(q) != len(self.joint_names):
            raise InputError(f"robot state has {len(q)} joint positions, the robot {len(self.joint_names)}")
        value = dict(zip(self.joint_names, q))
        poses = {self.root: np.asarray(state.T_world_base, float)}
        todo = [self.root]
        while todo:
            parent = todo.pop()
            for j in self.joints:
                if j.parent != parent:
                    continue
                M = np.eye(4)
                if j.kind in ("revolute", "continuous"):
                    M[:3, :3] = Rotation.from_rotvec(j.axis * value.get(j.name, 0.0)).as_matrix()
                elif j.kind == "prismatic":
                    M[:3, 3] = j.axis * value.get(j.name, 0.0)
                poses[j.child] = poses[parent] @ j.T @ M
                todo.append(j.child)
        return poses

    def surface(self, state: RobotState) -> np.ndarray:
        """(M, 3) world points on the links' collision surfaces."""
        poses = self.link_poses(state)
        return np.concatenate([p @ poses[k][:3, :3].T + poses[k][:3, 3] for k, p in self.samples.items() if k in poses])

    def near(self, points_world: np.ndarray, state: RobotState, margin_m: float) -> np.ndarray:
        """(P,) True for the points within ``margin_m`` of the robot's surface."""
        if not len(points_world):
            return np.zeros(0, bool)
        d, _ = cKDTree(self.surface(state)).query(points_world, k=1, distance_upper_bound=margin_m)
        return np.isfinite(d)


@functools.lru_cache(maxsize=1)
def panda() -> RobotModel:
    """The Franka Panda of pybullet_data's ``franka_panda/panda.urdf`` (the simulator's robot)."""
    import pybullet_data

    return RobotModel(Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf", PANDA_JOINTS)
