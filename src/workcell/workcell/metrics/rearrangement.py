"""Rearrangement error (thesis Table 4.4): final distance of each object to its goal position.

An object that left the table (outside its extents, or fallen below its surface) scores the thesis's
fixed 1 m penalty instead of its distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workcell.errors import InputError

OFF_TABLE_PENALTY_M = 1.0


@dataclass(frozen=True)
class TableExtent:
    """The table top in ``world``: x/y bounds (metres) and the surface height.

    Defaults: the simulated table (sim_bridge SimConfig.table_size 1.3 x 1.2 m, centred on the
    world origin, surface at z = 0).
    """

    x_min: float = -0.65
    x_max: float = 0.65
    y_min: float = -0.6
    y_max: float = 0.6
    surface_z: float = 0.0
    fell_margin_m: float = 0.05  # an object whose centre is this far below the surface fell off

    def on_table(self, xyz: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(xyz)
        return (
            (p[:, 0] >= self.x_min)
            & (p[:, 0] <= self.x_max)
            & (p[:, 1] >= self.y_min)
            & (p[:, 1] <= self.y_max)
            & (p[:, 2] >= self.surface_z - self.fell_margin_m)
        )


def rearrangement_errors(
    final_xyz: np.ndarray,
    goal_xyz: np.ndarray,
    table: TableExtent | None = None,
    planar: bool = True,
    penalty_m: float = OFF_TABLE_PENALTY_M,
) -> np.ndarray:
    """(n,) per-object error in metres: planar (xy) or 3D distance to goal, penalty if off the table."""
    f, g = np.atleast_2d(np.asarray(final_xyz, float)), np.atleast_2d(np.asarray(goal_xyz, float))
    if f.shape != g.shape or f.shape[1] != 3:
        raise InputError(f"final {f.shape} and goal {g.shape} positions must both be (n, 3)")
    dims = 2 if planar else 3
    d = np.linalg.norm(f[:, :dims] - g[:, :dims], axis=1)
    on = (table or TableExtent()).on_table(f)
    return np.where(on, d, penalty_m)
