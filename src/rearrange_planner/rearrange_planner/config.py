"""Configuration of the rearrangement planner: one documented dataclass per part.

`PlannerConfig` gathers them; the node fills it from ROS parameters
(ros_ws/config/rearrange_planner.yaml), the benchmark and the demo from their flags.
No magic numbers in the planner code: every tolerance and budget lives here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from workcell.errors import ConfigError

LATENT_METRICS = ("cosine", "l2")


@dataclass(frozen=True)
class MatchConfig:
    """Matching current objects to goal objects by latent similarity.

    metric: "cosine" (1 - cosine similarity, the default) or "l2" (Euclidean, as the thesis's
        APEX matcher uses on z_what).
    max_cost: a pair whose cost exceeds this is rejected (the object matches nothing).
        Cosine costs lie in [0, 2]; for "l2" the scale depends on the latent space.
    ambiguity_margin: a match is reported ambiguous when another candidate's cost is within
        this margin of the chosen one (for either the current or the goal object).
    """

    metric: str = "cosine"
    max_cost: float = 0.5
    ambiguity_margin: float = 0.05

    def __post_init__(self) -> None:
        if self.metric not in LATENT_METRICS:
            raise ConfigError(f"match metric must be one of {LATENT_METRICS}, got {self.metric!r}")
        if not self.max_cost > 0:
            raise ConfigError(f"match max_cost must be > 0, got {self.max_cost}")
        if self.ambiguity_margin < 0:
            raise ConfigError(f"match ambiguity_margin must be >= 0, got {self.ambiguity_margin}")


@dataclass(frozen=True)
class ToleranceConfig:
    """When an object counts as placed at its goal.

    position_m: planar (xy) distance between the perceived object centre and its goal.
    yaw_rad: yaw difference, taken modulo the object's symmetry period (a box looks the same
        after half a turn; a cylinder at any yaw), so symmetric objects are not re-placed.
    check_yaw: if False only the position counts (the thesis's Table 4.4 metric is position only).
    square_ratio: a perceived box whose two footprint sides differ by less than this fraction
        has no observable heading (cans, fruit, square boxes): its yaw is not checked.
    """

    position_m: float = 0.02
    yaw_rad: float = math.radians(15.0)
    check_yaw: bool = True
    square_ratio: float = 0.2

    def __post_init__(self) -> None:
        if not self.position_m > 0 or not self.yaw_rad > 0:
            raise ConfigError("tolerances must be > 0")


@dataclass(frozen=True)
class WorkspaceConfig:
    """Where the planner may put objects out of the way, in `world` (metres).

    x_min..y_max: a rectangle around the region the scenes use; buffer places lie on its
        edges, ``buffer_band_m`` inside (the default surrounds sim_bridge's object workspace
        x [-0.18, 0.15], y [-0.25, 0.25], so a buffered object blocks no goal place).
    robot_base_xy, reach_min_m, reach_max_m: a buffer place must lie in this planar distance
        band from the robot base (the top-down grasp of the Panda at panda_link0 (-0.55, 0)
        reaches about 0.36-0.75 m, measured with sim_bridge's pick_place dry runs; the default
        keeps a margin for taller objects).
    clearance_m: extra free space required around an object's footprint when checking that a
        place is free (placement error).
    footprint: "circle" (disc of half the footprint diagonal: conservative, the test the
        sim_bridge pick-and-place applies before it accepts a target) or "rectangle" (oriented box).
    buffer_spacing_m: spacing of the candidate buffer places along the edges.
    """

    x_min: float = -0.28
    x_max: float = 0.20
    y_min: float = -0.36
    y_max: float = 0.36
    robot_base_xy: tuple[float, float] = (-0.55, 0.0)
    reach_min_m: float = 0.42
    reach_max_m: float = 0.70
    clearance_m: float = 0.005
    footprint: str = "circle"
    buffer_band_m: float = 0.0
    buffer_spacing_m: float = 0.04

    def __post_init__(self) -> None:
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise ConfigError(f"workspace bounds are empty: x [{self.x_min}, {self.x_max}] y [{self.y_min}, {self.y_max}]")
        if self.footprint not in ("circle", "rectangle"):
            raise ConfigError(f"footprint must be 'circle' or 'rectangle', got {self.footprint!r}")
        if self.clearance_m < 0 or self.buffer_band_m < 0 or self.buffer_spacing_m <= 0:
            raise ConfigError("workspace clearance and buffer band must be >= 0, buffer spacing > 0")
        if not 0 <= self.reach_min_m < self.reach_max_m:
            raise ConfigError("reach band must satisfy 0 <= reach_min_m < reach_max_m")


@dataclass(frozen=True)
class HandConfig:
    """Room the open gripper needs around an object it picks or places (top-down grasp).

    Defaults: the Panda hand as sim_bridge measures it from the URDF (fingers +-0.06 m along
    the finger axis and +-0.015 m across, from the tips up 0.05 m; the hand body +-0.11 m x
    +-0.04 m from 0.047 m above the tips) and its grasp depth (tips 0.035 m below the object
    top, at most 60 % of its height). An object in that volume blocks the pick or the place.
    enabled: False to check footprints only.
    max_grasp_width_m / grasp_width_slack_m: a perceived footprint narrower side between the two
        (0.076 m and 0.076 + 0.03 m) is sent to the robot as 0.076 m, so that the grasp is tried:
        a box from one view is an estimate (DreamUp3D's is about 2 cm too wide on the 5 cm side of
        the potted meat can: its completion voxels are 3.5 cm apart), the gripper opens fully
        anyway, and the robot checks the grasp by finger contact. Wider estimates are sent as they
        are (the robot refuses them: too wide for the gripper).
    """

    enabled: bool = True
    max_grasp_width_m: float = 0.076  # sim_bridge's MAX_GRASP_WIDTH (the Panda opens to 0.08 m)
    grasp_width_slack_m: float = 0.03
    fingers_half: tuple[float, float] = (0.06, 0.015)
    hand_half: tuple[float, float] = (0.11, 0.04)
    hand_above_tips: float = 0.047
    grasp_depth: float = 0.035
    margin: float = 0.015
    symmetric_directions: int = 8  # grasp directions tried for objects whose yaw does not matter


@dataclass(frozen=True)
class PlannerConfig:
    """Everything the heuristic policy needs.

    max_steps: step budget: pick-and-place attempts in one episode (moves, buffer moves and retries).
        0 means 3 x (number of goal objects) + 2.
    max_retries: failed attempts allowed per object before the planner gives up on it.
    max_moves_per_object: successful moves allowed per object (stops endless re-placing when
        perception noise keeps an object just outside the tolerance).
    neighbour_radius_m: after a collision while picking or placing an object, the nearest other
        object whose centre is within this distance is moved to the buffer before the retry.
    """

    match: MatchConfig = field(default_factory=MatchConfig)
    tolerance: ToleranceConfig = field(default_factory=ToleranceConfig)
    workspace: WorkspaceConfig = field(default_factory=WorkspaceConfig)
    hand: HandConfig = field(default_factory=HandConfig)
    max_steps: int = 0
    max_retries: int = 2
    max_moves_per_object: int = 3
    neighbour_radius_m: float = 0.2

    def __post_init__(self) -> None:
        if self.max_steps < 0 or self.max_retries < 0 or self.max_moves_per_object < 1:
            raise ConfigError("max_steps and max_retries must be >= 0, max_moves_per_object >= 1")

    def step_budget(self, n_goal_objects: int) -> int:
        return self.max_steps if self.max_steps > 0 else 3 * n_goal_objects + 2
