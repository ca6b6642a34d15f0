"""Plain typed records that travel between the modules of the stack.

No rclpy, no torch: numpy arrays with their shapes written down. Node files convert
ROS messages to and from these (workcell.ros.conversions); models, metrics, bags and
the planner only see these.

Conventions
- Poses are ``Pose`` records: position (3,) metres and quaternion (4,) in x, y, z, w order.
- ``T_a_b`` is a 4x4 homogeneous transform that maps points in frame b to frame a.
- Depth is float32 metres, 0 where there is no return (never NaN inside a record).
- Instance masks are uint16 label images, 0 = background, k = object with mask_id k.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np


class Symmetry(str, Enum):
    """Rotational symmetry of an object, for symmetry-aware pose metrics."""

    NONE = "none"
    Z = "z"  # continuous symmetry about the object's z axis (cylinders, bowls)
    FULL = "full"  # any rotation (spheres)


@dataclass(frozen=True)
class Pose:
    """A rigid pose: ``position`` (3,) in metres, ``quaternion`` (4,) as x, y, z, w."""

    position: np.ndarray
    quaternion: np.ndarray

    @staticmethod
    def identity() -> Pose:
        return Pose(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))

    @staticmethod
    def from_matrix(T: np.ndarray) -> Pose:
        from workcell.geometry import matrix_to_quaternion

        return Pose(np.asarray(T[:3, 3], dtype=float).copy(), matrix_to_quaternion(T[:3, :3]))

    def matrix(self) -> np.ndarray:
        """4x4 homogeneous matrix of this pose."""
        from workcell.geometry import quaternion_to_matrix

        T = np.eye(4)
        T[:3, :3] = quaternion_to_matrix(self.quaternion)
        T[:3, 3] = self.position
        return T


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera (plumb_bob with zero distortion for the simulated D415/D435).

    K: (3, 3) intrinsics. D: (5,) distortion. frame_id: the optical frame.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))
    frame_id: str = "camera_color_optical_frame"

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])


@dataclass(frozen=True)
class RobotState:
    """What the robot knows of itself at a frame's time: its proprioception, not ground truth.

    joint_positions: (9,) panda_joint1..7, panda_finger_joint1..2 (``/joint_states`` on the live robot).
    T_world_base: (4, 4) the base's pose, panda_link0 in ``world`` (its static TF).
    """

    joint_positions: np.ndarray
    T_world_base: np.ndarray


@dataclass(frozen=True)
class RGBDFrame:
    """One aligned RGB-D frame.

    rgb: (H, W, 3) uint8. depth: (H, W) float32 metres, 0 = no return.
    T_world_camera: (4, 4) optical frame -> world, or None if unknown.
    stamp_ns: the input stamp (nanoseconds), copied to every output.
    robot: the robot's joint state and base pose at the frame, where known (a scene file that records them,
    or /joint_states and TF on the live topic), so that perception can leave out the robot's own points.
    """

    rgb: np.ndarray
    depth: np.ndarray
    camera: CameraModel
    T_world_camera: np.ndarray | None
    stamp_ns: int = 0
    robot: RobotState | None = None


@dataclass(frozen=True)
class ObjectState:
    """Ground truth (or an estimate) of one object in ``world``.

    size: (3,) full box extents in the object's own frame (metres).
    mask_id: label of the object in instance masks.
    """

    name: str
    class_id: str
    pose: Pose
    size: np.ndarray
    mask_id: int
    symmetry: Symmetry = Symmetry.NONE


@dataclass(frozen=True)
class ObjectEstimate:
    """One object as perception sees it.

    id: stable object/track id (string, as in vision_msgs ``id``).
    mask_id: its value in the SceneEstimate's instance mask.
    pose/size: minimum-volume box in ``world`` (size = full extents, metres).
    latent: (D,) float32 latent vector (z_what for APEX), or None.
    bbox2d: (cx, cy, w, h) in pixels, or None.
    points: (P, 3) reconstructed/observed surface points in ``world``, or None.
    """

    id: str
    mask_id: int
    score: float
    pose: Pose | None = None
    size: np.ndarray | None = None
    latent: np.ndarray | None = None
    bbox2d: tuple[float, float, float, float] | None = None
    class_id: str = ""
    points: np.ndarray | None = None


@dataclass
class SceneEstimate:
    """What a perception pipeline returns for one frame.

    instance_mask: (H, W) uint16, 0 = background, same size as the input colour image.
    objects: one ObjectEstimate per non-zero label.
    timings: named stage durations in seconds (for diagnostics and benchmarks).
    """

    stamp_ns: int
    instance_mask: np.ndarray
    objects: list[ObjectEstimate]
    timings: dict[str, float] = field(default_factory=dict)
    extras: dict[str, np.ndarray] = field(default_factory=dict)
