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
    square_ratio: a box whose two footprint sides differ by less than this fraction is
        treated as having a quarter-turn symmetry.
    """

    position_m: float = 0.02
    yaw_rad: float = math.radians(15.0)
    check_yaw: bool = True
    square_ratio: float = 0.1

    def __post_init__(self) -> None:
        if not self.position_m > 0 or not self.yaw_rad > 0:
            raise ConfigError("tolerances must be > 0")


@dataclass(frozen=True)
class WorkspaceConfig:
    """The table region the planner may use, in `world` (metres).

    x_min..y_max: the part of the table top the robot can reach and place on.
    clearance_m: extra free space required around an object's footprint when checking that a
        place is free (gripper fingers and placement error).
    buffer_band_m: buffer places lie this far inside the workspace edge (object centre).
    buffer_spacing_m: spacing of the candidate buffer places along the edges.
    """

    x_min: float = 0.30
    x_max: float = 0.70
    y_min: float = -0.30
    y_max: float = 0.30
    clearance_m: float = 0.015
    buffer_band_m: float = 0.06
    buffer_spacing_m: float = 0.05

    def __post_init__(self) -> None:
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise ConfigError(f"workspace bounds are empty: x [{self.x_min}, {self.x_max}] y [{self.y_min}, {self.y_max}]")
        if self.clearance_m < 0 or self.buffer_band_m <= 0 or self.buffer_spacing_m <= 0:
            raise ConfigError("workspace clearance must be >= 0, buffer band and spacing > 0")


@dataclass(frozen=True)
class PlannerConfig:
    """Everything the heuristic policy needs.

    max_steps: step budget: pick-and-place attempts in one episode (moves, buffer moves and retries).
        0 means 3 x (number of goal objects) + 2.
    max_retries: failed attempts allowed per object before the planner gives up on it.
    max_moves_per_object: successful moves allowed per object (stops endless re-placing when
        perception noise keeps an object just outside the tolerance).
    """

    match: MatchConfig = field(default_factory=MatchConfig)
    tolerance: ToleranceConfig = field(default_factory=ToleranceConfig)
    workspace: WorkspaceConfig = field(default_factory=WorkspaceConfig)
    max_steps: int = 0
    max_retries: int = 2
    max_moves_per_object: int = 3

    def __post_init__(self) -> None:
        if self.max_steps < 0 or self.max_retries < 0 or self.max_moves_per_object < 1:
            raise ConfigError("max_steps and max_retries must be >= 0, max_moves_per_object >= 1")

    def step_budget(self, n_goal_objects: int) -> int:
        return self.max_steps if self.max_steps > 0 else 3 * n_goal_objects + 2
