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
from dataclasses import dataclass, field, replace

import numpy as np

from rearrange_planner.config import HandConfig, PlannerConfig, ToleranceConfig, WorkspaceConfig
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


def footprint_radius(extent: np.ndarray) -> float:
    """Half the diagonal of a footprint: the disc about its centre that holds it at any yaw. The
    simulator spaces the objects of a scene by these discs (plus a gap), and its pick-and-place
    refuses a target by them, so every layout it builds passes this test. (A world-axis-aligned
    box's diagonal, used before, is up to 1.4 times larger for a long object at 45 degrees: goal
    layouts the simulator had built were judged occupied and the planner got stuck.)"""
    return 0.5 * float(np.hypot(extent[0], extent[1]))


def footprints_overlap(xy_a: np.ndarray, yaw_a: float, ext_a: np.ndarray, xy_b: np.ndarray, yaw_b: float,
                       ext_b: np.ndarray, pad: float = 0.0, shape: str = "circle") -> bool:
    """Whether two footprints overlap (with ``pad`` of clearance around the first).

    shape "circle": discs of half the footprint diagonal (conservative at any yaw; exactly the test
    the sim_bridge pick-and-place uses to refuse an occupied target); "rectangle": oriented boxes (SAT).
    """
    if shape == "circle":
        ra, rb = footprint_radius(ext_a), footprint_radius(ext_b)
        return float(np.linalg.norm(np.asarray(xy_a, float)[:2] - np.asarray(xy_b, float)[:2])) < ra + rb + pad
    return rectangles_overlap(rectangle_corners(xy_a, yaw_a, ext_a, pad), rectangle_corners(xy_b, yaw_b, ext_b))


def blockers_of(
    moving: int, xy: np.ndarray, yaw: float, current: list[SceneObject], clearance: float,
    extent: np.ndarray | None = None, shape: str = "circle",
) -> list[int]:
    """Indices of current objects (other than ``moving``) whose footprint overlaps the place."""
    ext = current[moving].extent if extent is None else extent
    return [i for i, o in enumerate(current)
            if i != moving and footprints_overlap(xy, yaw, ext, o.xy, o.yaw, o.extent, clearance, shape)]


def grasp_directions(obj: SceneObject, yaw: float, hand: HandConfig) -> list[float]:
    """Finger-axis angles (world) a top-down grasp of ``obj`` at heading ``yaw`` may use.

    The fingers close across the narrower footprint side; an object whose yaw does not matter
    (yaw_period 0: rotationally symmetric, or a perceived box that looks square) may be grasped
    from any of ``hand.symmetric_directions`` directions.
    """
    if obj.yaw_period <= 0:
        n = max(hand.symmetric_directions, 1)
        return [k * math.pi / n for k in range(n)]
    return [yaw if obj.extent[0] <= obj.extent[1] else yaw + math.pi / 2]


def hand_blockers(moving: int, xy: np.ndarray, yaw: float, current: list[SceneObject], hand: HandConfig) -> list[int]:
    """Objects in the way of the open gripper picking or placing ``current[moving]`` at (xy, yaw).

    Empty when some grasp direction is clear; otherwise the blockers of the least blocked one.
    """
    if not hand.enabled:
        return []
    obj = current[moving]
    tip_z = float(obj.position[2]) + obj.height / 2 - min(hand.grasp_depth, 0.6 * obj.height)
    best: list[int] | None = None
    for ang in grasp_directions(obj, yaw, hand):
        u = np.array([math.cos(ang), math.sin(ang)])
        v = np.array([-u[1], u[0]])
        blk = []
        for i, o in enumerate(current):
            if i == moving:
                continue
            d = o.xy - np.asarray(xy, float)[:2]
            a, b = abs(float(d @ u)), abs(float(d @ v))
            r = footprint_radius(o.extent) + hand.margin
            top = float(o.position[2]) + o.height / 2
            if (top > tip_z and a < hand.fingers_half[0] + r and b < hand.fingers_half[1] + r) or (
                    top > tip_z + hand.hand_above_tips and a < hand.hand_half[0] + r and b < hand.hand_half[1] + r):
                blk.append(i)
        if not blk:
            return []
        if best is None or len(blk) < len(best):
            best = blk
    return best or []


def place_blockers(moving: int, xy: np.ndarray, yaw: float, current: list[SceneObject], config: PlannerConfig) -> list[int]:
    """Objects that keep ``current[moving]`` from being put at (xy, yaw): footprint overlap or no room for the hand."""
    ws = config.workspace
    blk = blockers_of(moving, xy, yaw, current, ws.clearance_m, shape=ws.footprint)
    return sorted(set(blk) | set(hand_blockers(moving, xy, yaw, current, config.hand)))


def pick_blockers(moving: int, current: list[SceneObject], config: PlannerConfig) -> list[int]:
    """Objects that keep the open gripper from reaching ``current[moving]`` where it stands."""
    return hand_blockers(moving, current[moving].xy, current[moving].yaw, current, config.hand)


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


def flip_period(current: SceneObject, goal: SceneObject) -> float:
    """The half turn (or less) after which the object looks the same, or 0 when there is none
    (no symmetry: 2 pi) or yaw does not matter (period 0)."""
    period = goal.yaw_period if goal.yaw_period else current.yaw_period
    if period <= 0 or current.yaw_period <= 0 or period > math.pi + 1e-9:
        return 0.0
    return period


def at_goal(current: SceneObject, goal: SceneObject, tol: ToleranceConfig) -> bool:
    d = float(np.linalg.norm(current.xy - goal.xy))
    if d > tol.position_m:
        return False
    return (not tol.check_yaw) or yaw_error(current, goal) <= tol.yaw_rad


# --- buffer places ------------------------------------------------------------------------


def buffer_candidates(ws: WorkspaceConfig) -> np.ndarray:
    """(M, 2) candidate buffer centres along the four workspace edges, ``buffer_band_m`` inside,
    within the robot's reach band."""
    x0, x1 = ws.x_min + ws.buffer_band_m, ws.x_max - ws.buffer_band_m
    y0, y1 = ws.y_min + ws.buffer_band_m, ws.y_max - ws.buffer_band_m
    pts: list[tuple[float, float]] = []
    nx = max(int(math.floor((x1 - x0) / ws.buffer_spacing_m)), 0) + 1
    ny = max(int(math.floor((y1 - y0) / ws.buffer_spacing_m)), 0) + 1
    for x in np.linspace(x0, x1, nx):
        pts += [(x, y0), (x, y1)]
    for y in np.linspace(y0, y1, ny)[1:-1]:
        pts += [(x0, y), (x1, y)]
    P = np.array(pts, dtype=float).reshape(-1, 2)
    r = np.linalg.norm(P - np.asarray(ws.robot_base_xy, float), axis=1)
    return P[(r >= ws.reach_min_m) & (r <= ws.reach_max_m)]


def choose_buffer_place(
    moving: int, current: list[SceneObject], pending: list[tuple[int, SceneObject]],
    config: PlannerConfig, exclude: list[np.ndarray] | None = None,
) -> np.ndarray | None:
    """The free buffer place nearest the moving object, or None.

    Free: no footprint overlap and room for the hand there, and, with the object put there,
    it blocks neither the goal place nor the pick of any object still to be placed.
    pending: (current index, goal object) of the objects still to be placed (other than the
    moving one). exclude: places already tried and failed.
    """
    ws = config.workspace
    obj = current[moving]
    best, best_d = None, math.inf
    for xy in buffer_candidates(ws):
        d = float(np.linalg.norm(xy - obj.xy))
        if d >= best_d or d < 2 * ws.clearance_m + 0.01:
            continue  # farther than the best so far, or no move at all
        if exclude and any(np.linalg.norm(xy - e) < 1e-6 for e in exclude):
            continue
        if place_blockers(moving, xy, obj.yaw, current, config):
            continue
        moved = list(current)
        moved[moving] = replace(obj, position=np.array([xy[0], xy[1], obj.position[2]]))
        if any(moving in place_blockers(i, g.xy, place_yaw(current[i], g), moved, config)
               or moving in pick_blockers(i, moved, config) for i, g in pending if i != moving):
            continue
        best, best_d = xy, d
    return best


# --- the decision -------------------------------------------------------------------------


@dataclass
class PolicyState:
    """What the policy remembers between steps (keyed by goal id, or current id for unmatched objects).

    failures: failed attempts per key. moves: successful moves per key.
    buffered: keys of objects now waiting in the buffer. given_up: keys abandoned.
    failed_buffer_places: buffer places that failed (unreachable) per key.
    clear_around: keys whose last attempt collided (the arm or the held object hit a neighbour):
        the next attempt first moves the nearest neighbour to the buffer.
    via_buffer: keys whose PLACE was unreachable a second time in a row: the next attempt goes
        through a buffer place first (another start pose and wrist turn).
    yaw_flipped: keys whose next PLACE asks for the goal yaw plus the object's symmetry period
        (a box put down after a half turn looks the same): set by an unreachable PLACE, as the
        wrist may reach the other heading; toggled by each further one.
    unreachable: unreachable PLACE attempts per key.
    """

    failures: dict[str, int] = field(default_factory=dict)
    moves: dict[str, int] = field(default_factory=dict)
    buffered: set[str] = field(default_factory=set)
    given_up: set[str] = field(default_factory=set)
    failed_buffer_places: dict[str, list[np.ndarray]] = field(default_factory=dict)
    clear_around: set[str] = field(default_factory=set)
    via_buffer: set[str] = field(default_factory=set)
    yaw_flipped: set[str] = field(default_factory=set)
    unreachable: dict[str, int] = field(default_factory=dict)

    def record(self, key: str, kind: ActionKind, success: bool, failure: str, place_xy: np.ndarray | None,
               max_retries: int) -> bool:
        """Book an outcome; True when the object was given up just now."""
        if success:
            self.moves[key] = self.moves.get(key, 0) + 1
            (self.buffered.add if kind is ActionKind.BUFFER else self.buffered.discard)(key)
            return False
        self.failures[key] = self.failures.get(key, 0) + 1
        if kind is ActionKind.BUFFER and place_xy is not None:
            self.failed_buffer_places.setdefault(key, []).append(np.asarray(place_xy, float))
        if failure in RECOVER_BY_CLEARING:
            self.clear_around.add(key)
        elif failure in RECOVER_VIA_BUFFER and kind is ActionKind.PLACE:
            n = self.unreachable[key] = self.unreachable.get(key, 0) + 1
            self.yaw_flipped ^= {key}  # try the other symmetric heading first (no extra move) ...
            if n % 2 == 0:
                self.via_buffer.add(key)  # ... then another start pose
        if failure in NO_RETRY or self.failures[key] > max_retries:
            self.given_up.add(key)
            return True
        return False


# failure names (workcell_msgs/PickPlace FAILURE_*, lower case) and the policy's recovery
RECOVER_BY_CLEARING = ("collision", "grasp_missed")
RECOVER_VIA_BUFFER = ("unreachable",)
NO_RETRY = ("invalid_goal",)


def placed_goals(current: list[SceneObject], goal: list[SceneObject], match: MatchResult, tol: ToleranceConfig) -> list[int]:
    """Goal indices whose matched object is at its goal."""
    return [m.goal for m in match.matches if at_goal(current[m.current], goal[m.goal], tol)]


def object_key(i: int, current: list[SceneObject], goal: list[SceneObject], match: MatchResult) -> str:
    """Goal id of a matched current object, else its own id (unmatched objects)."""
    j = match.goal_of(i)
    return goal[j].id if j is not None else current[i].id


def decide(
    current: list[SceneObject], goal: list[SceneObject], match: MatchResult, state: PolicyState, config: PlannerConfig,
) -> Action:
    """The next sub-task of the heuristic policy (see the module docstring)."""
    tol = config.tolerance
    placed = set(placed_goals(current, goal, match, tol))
    pending = [m for m in match.matches if m.goal not in placed]
    if not pending:
        return Action(ActionKind.DONE, reason="every matched object is at its goal")

    def movable(key: str) -> bool:
        return key not in state.given_up and state.moves.get(key, 0) < config.max_moves_per_object

    workable = [m for m in pending if movable(goal[m.goal].id)]
    if not workable:
        return Action(ActionKind.STUCK, reason="the objects not at their goal were given up after retries or moves")
    # objects in the buffer last (thesis: the moved-away object is placed at the end), then
    # objects that failed before (others may clear their way)
    workable.sort(key=lambda m: (goal[m.goal].id in state.buffered, state.failures.get(goal[m.goal].id, 0), m.goal))
    pending_pairs = [(m.current, goal[m.goal]) for m in pending]

    def buffer_action(i: int, reason: str) -> Action | None:
        key = object_key(i, current, goal, match)
        if not movable(key):
            return None
        if pick_blockers(i, current, config):
            return None  # its own neighbours must go first
        xy = choose_buffer_place(i, current, pending_pairs, config,
                                 exclude=state.failed_buffer_places.get(key))
        if xy is None:
            return None
        return Action(ActionKind.BUFFER, current=i, goal=match.goal_of(i) if match.goal_of(i) is not None else -1,
                      place_xy=xy, place_yaw=current[i].yaw, reason=reason)

    blocked: dict[int, list[int]] = {}
    for m in workable:
        g = goal[m.goal]
        key = g.id
        if key in state.clear_around:
            # the last attempt collided: move the nearest neighbour out of the way first
            state.clear_around.discard(key)
            near = sorted((float(np.linalg.norm(o.xy - current[m.current].xy)), i) for i, o in enumerate(current)
                          if i != m.current)
            for d, i in near:
                if d > config.neighbour_radius_m:
                    break
                act = buffer_action(i, f"clearing around {current[m.current].id} after a collision")
                if act is not None:
                    return act
        if key in state.via_buffer:
            state.via_buffer.discard(key)
            act = buffer_action(m.current, "the goal was unreachable from here: going through a buffer place")
            if act is not None:
                return act
        yaw = place_yaw(current[m.current], g)
        if key in state.yaw_flipped:
            yaw = wrap_angle(yaw + flip_period(current[m.current], g))
        blk = sorted(set(place_blockers(m.current, g.xy, yaw, current, config))
                     | set(pick_blockers(m.current, current, config)))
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

    for i in sorted(candidates, key=rank):
        act = buffer_action(i, "every remaining goal place is occupied")
        if act is not None:
            return act
    return Action(ActionKind.STUCK, reason="every remaining goal place is occupied and no buffer place is free")
