"""The thesis's heuristic rearrangement policy (ch. 4.4.3), one decision at a time.

Given the current objects, the goal objects and their matching, `decide` returns the next
sub-task:
1. every matched object perceived at its goal (position and symmetry-aware yaw tolerance)
   -> DONE;
2. otherwise, among the matched objects not at their goal (and not given up), the first whose
   goal place is free (no other object's footprint overlaps it, with clearance) -> PLACE it;
   objects waiting in the buffer come last, as in the thesis ("moved to its target at the end");
3. if every remaining goal place is occupied, move one blocker - preferably an unsorted object,
   otherwise an unmatched one, and an already placed object only as the last resort - to a free
   buffer place at the workspace edge -> BUFFER;
4. if there is no such move -> STUCK.

Footprints are oriented rectangles in the table plane; overlap is tested with the separating
axis theorem. Pure numpy: unit-testable without a simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rearrange_planner.config import PlannerConfig, ToleranceConfig, WorkspaceConfig
from rearrange_planner.records import Action, ActionKind, MatchResult, SceneObject, wrap_angle

# --- footprints ---------------------------------------------------------------------------


def rectangle_corners(xy: np.ndarray, yaw: float, extent: np.ndarray, pad: float = 0.0) -> np.ndarray:
    """(4, 2) corners of an oriented rectangle of side lengths ``extent`` (+ 2*pad) centred at xy."""
    hx, hy = extent[0] / 2.0 + pad, extent[1] / 2.0 + pad
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(xy, float)[:2]


def rectangles_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex quadrilaterals given as (4, 2) corners."""
    for poly in (a, b):
        for k in range(4):
            edge = poly[(k + 1) % 4] - poly[k]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def footprint(obj: SceneObject, xy: np.ndarray | None = None, yaw: float | None = None, pad: float = 0.0) -> np.ndarray:
    return rectangle_corners(obj.xy if xy is None else xy, obj.yaw if yaw is None else yaw, obj.extent, pad)


def blockers_of(
    moving: int, xy: np.ndarray, yaw: float, current: list[SceneObject], clearance: float,
    extent: np.ndarray | None = None,
) -> list[int]:
    """Indices of current objects (other than ``moving``) whose footprint overlaps the place."""
    ext = current[moving].extent if extent is None else extent
    place = rectangle_corners(xy, yaw, ext, pad=clearance)
    return [i for i, o in enumerate(current) if i != moving and rectangles_overlap(place, footprint(o))]


# --- goal tests ---------------------------------------------------------------------------


def yaw_error(current: SceneObject, goal: SceneObject) -> float:
    """Symmetry-aware yaw difference (radians, >= 0): 0 when yaw does not matter."""
    period = goal.yaw_period if goal.yaw_period else current.yaw_period
    if period <= 0 or current.yaw_period <= 0:
        return 0.0
    return abs(wrap_angle(goal.yaw - current.yaw, period))


def place_yaw(current: SceneObject, goal: SceneObject) -> float:
    """Target yaw for the pick pose frame: the goal yaw reached by the smallest symmetric turn."""
    period = goal.yaw_period if goal.yaw_period else current.yaw_period
    if period <= 0 or current.yaw_period <= 0:
        return current.yaw  # yaw does not matter: do not turn
    return current.yaw + wrap_angle(goal.yaw - current.yaw, period)


def at_goal(current: SceneObject, goal: SceneObject, tol: ToleranceConfig) -> bool:
    d = float(np.linalg.norm(current.xy - goal.xy))
    if d > tol.position_m:
        return False
    return (not tol.check_yaw) or yaw_error(current, goal) <= tol.yaw_rad


# --- buffer places ------------------------------------------------------------------------


def buffer_candidates(ws: WorkspaceConfig) -> np.ndarray:
    """(M, 2) candidate buffer centres along the four workspace edges, ``buffer_band_m`` inside."""
    x0, x1 = ws.x_min + ws.buffer_band_m, ws.x_max - ws.buffer_band_m
    y0, y1 = ws.y_min + ws.buffer_band_m, ws.y_max - ws.buffer_band_m
    pts: list[tuple[float, float]] = []
    nx = max(int(math.floor((x1 - x0) / ws.buffer_spacing_m)), 0) + 1
    ny = max(int(math.floor((y1 - y0) / ws.buffer_spacing_m)), 0) + 1
    for x in np.linspace(x0, x1, nx):
        pts += [(x, y0), (x, y1)]
    for y in np.linspace(y0, y1, ny)[1:-1]:
        pts += [(x0, y), (x1, y)]
    return np.array(pts, dtype=float).reshape(-1, 2)


def choose_buffer_place(
    moving: int, current: list[SceneObject], reserved: list[tuple[np.ndarray, float, np.ndarray]],
    ws: WorkspaceConfig, exclude: list[np.ndarray] | None = None,
) -> np.ndarray | None:
    """The free buffer place nearest the moving object, or None.

    reserved: (xy, yaw, extent) goal footprints of objects still to be placed (a buffer place
    must not block them). exclude: places already tried and failed.
    """
    obj = current[moving]
    best, best_d = None, math.inf
    for xy in buffer_candidates(ws):
        if exclude and any(np.linalg.norm(xy - e) < 1e-6 for e in exclude):
            continue
        if blockers_of(moving, xy, obj.yaw, current, ws.clearance_m):
            continue
        place = rectangle_corners(xy, obj.yaw, obj.extent, pad=ws.clearance_m)
        if any(rectangles_overlap(place, rectangle_corners(gxy, gyaw, gext)) for gxy, gyaw, gext in reserved):
            continue
        d = float(np.linalg.norm(xy - obj.xy))
        if d < best_d:
            best, best_d = xy, d
    return best


# --- the decision -------------------------------------------------------------------------


@dataclass
class PolicyState:
    """What the policy remembers between steps (keyed by goal id / current id).

    failures: failed attempts per goal object id. moves: successful moves per goal object id.
    buffered: goal ids of objects now waiting in the buffer. given_up: goal ids abandoned.
    failed_buffer_places: buffer places that failed (unreachable) per object id.
    """

    failures: dict[str, int] = field(default_factory=dict)
    moves: dict[str, int] = field(default_factory=dict)
    buffered: set[str] = field(default_factory=set)
    given_up: set[str] = field(default_factory=set)
    failed_buffer_places: dict[str, list[np.ndarray]] = field(default_factory=dict)


def placed_goals(current: list[SceneObject], goal: list[SceneObject], match: MatchResult, tol: ToleranceConfig) -> list[int]:
    """Goal indices whose matched object is at its goal."""
    return [m.goal for m in match.matches if at_goal(current[m.current], goal[m.goal], tol)]


def decide(
    current: list[SceneObject], goal: list[SceneObject], match: MatchResult, state: PolicyState, config: PlannerConfig,
) -> Action:
    """The next sub-task of the heuristic policy (see the module docstring)."""
    tol, ws = config.tolerance, config.workspace
    placed = set(placed_goals(current, goal, match, tol))
    pending = [m for m in match.matches if m.goal not in placed]
    if not pending:
        return Action(ActionKind.DONE, reason="every matched object is at its goal")
    workable = [
        m for m in pending
        if goal[m.goal].id not in state.given_up and state.moves.get(goal[m.goal].id, 0) < config.max_moves_per_object
    ]
    if not workable:
        return Action(ActionKind.STUCK, reason="the objects not at their goal were given up after retries or moves")
    # objects in the buffer last (thesis: the moved-away object is placed at the end)
    workable.sort(key=lambda m: (goal[m.goal].id in state.buffered, m.goal))
    blocked: dict[int, list[int]] = {}
    for m in workable:
        g = goal[m.goal]
        yaw = place_yaw(current[m.current], g)
        blk = blockers_of(m.current, g.xy, yaw, current, ws.clearance_m)
        if not blk:
            return Action(ActionKind.PLACE, current=m.current, goal=m.goal, place_xy=g.xy.copy(), place_yaw=yaw,
                          reason="goal place is free")
        blocked[m.current] = blk
    # every remaining goal place is occupied: move one blocker to the buffer
    cur_to_goal = {m.current: m.goal for m in match.matches}
    placed_cur = {m.current for m in match.matches if m.goal in placed}
    candidates: set[int] = {b for blk in blocked.values() for b in blk}

    def rank(i: int) -> tuple[int, int]:
        if i in cur_to_goal and i not in placed_cur:
            return (0, i)  # an unsorted object
        if i not in cur_to_goal:
            return (1, i)  # an unmatched object (a distractor)
        return (2, i)  # an object already at its goal: last resort

    reserved = [(goal[m.goal].xy, goal[m.goal].yaw, goal[m.goal].extent) for m in pending]
    for i in sorted(candidates, key=rank):
        key = goal[cur_to_goal[i]].id if i in cur_to_goal else current[i].id
        if key in state.given_up:
            continue
        # do not reserve the blocker's own goal against itself
        own = cur_to_goal.get(i)
        res = [r for m, r in zip(pending, reserved) if m.goal != own]
        xy = choose_buffer_place(i, current, res, ws, exclude=state.failed_buffer_places.get(key))
        if xy is not None:
            return Action(ActionKind.BUFFER, current=i, goal=cur_to_goal.get(i, -1), place_xy=xy,
                          place_yaw=current[i].yaw, reason="every remaining goal place is occupied")
    return Action(ActionKind.STUCK, reason="every remaining goal place is occupied and no buffer place is free")
