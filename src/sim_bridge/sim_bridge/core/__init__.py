"""The simulator core: no rclpy. See docs/sim_bridge.md.

Public API (stable): SimConfig, CameraConfig, NoiseConfig, Workcell, SimFrame,
PickPlaceResult, FailureReason, CATALOGUE, HELDOUT, OBJECT_SETS, ObjectSpec.
"""

from sim_bridge.core.camera import CameraConfig, look_at_matrix
from sim_bridge.core.catalogue import CATALOGUE, HELDOUT, OBJECT_SETS, ObjectSpec
from sim_bridge.core.noise import NoiseConfig
from sim_bridge.core.pickplace import FailureReason, PickPlaceConfig, PickPlaceResult
from sim_bridge.core.workcell import SimConfig, SimFrame, Workcell

__all__ = [
    "CATALOGUE",
    "HELDOUT",
    "OBJECT_SETS",
    "CameraConfig",
    "FailureReason",
    "NoiseConfig",
    "ObjectSpec",
    "PickPlaceConfig",
    "PickPlaceResult",
    "SimConfig",
    "SimFrame",
    "Workcell",
    "look_at_matrix",
]
