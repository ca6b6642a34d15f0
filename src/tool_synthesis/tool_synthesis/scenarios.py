"""Reaching tasks: the five scenario types A-E of thesis Fig. 3.3, registered by name, and their task image.

Task frame (top-down, metres): the robot stands behind the boundary line y = 0 (the red line; two more
red lines, x = +-0.7, close the workspace at the sides) and may only reach into the workspace y > 0
with a tool. A task is a green target disc and axis-aligned blue obstacles (x0, y0, x1, y1). Each type
constrains the tool in its own way:

- A ``reach``: an open target; the tool must be long enough.
- B ``gap``: the target behind a wall with one gap; the tool must be thin enough (and long enough).
- C ``corner``: a block right in front of the target, open on both sides; the tool needs a hook long
  enough to reach around the block (shape), either way.
- D ``pocket``: as C, but the block runs to a side line, so only a hook pointing the right way works
  (orientation).
- E ``pocket_gap``: as D, with the open side narrowed to a corridor: thin handle, right-pointing hook,
  long enough. E is never in the training or validation splits (the held-out scenario type, as in the
  thesis's Table 3.2).

Each type also proposes tools likely to solve it, which the dataset mixes with tools from the generic
prior so that every split holds as many feasible as infeasible instances per type; the label always
comes from the trial (``feasibility.check``), never from the proposal.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tool_synthesis.geometry import HOOK, STICK, ToolParams
from workcell.errors import ConfigError

BOUNDARY_Y = 0.0  # the red line the robot stays behind
SIDE_X = 0.7  # the two side lines
FAR_Y = 1.3  # the side lines' far end
IMAGE_EXTENT = ((-0.8, 0.8), (-0.2, 1.4))  # x and y range the task image shows (a 1.6 m square)
TARGET_RADIUS = 0.04
LINE_WIDTH = 0.02

RED = np.array([0.85, 0.1, 0.1])
GREEN = np.array([0.1, 0.75, 0.2])
BLUE = np.array([0.15, 0.3, 0.85])


@dataclass(frozen=True)
class Task:
    """One reaching task: scenario type name, target centre (x, y), obstacles (K, 4) as x0, y0, x1, y1."""

    scenario: str
    target: tuple[float, float]
    obstacles: np.ndarray
    target_radius: float = TARGET_RADIUS

    def to_vector(self, max_obstacles: int = 4) -> np.ndarray:
        """(3 + 4 * max_obstacles,): target x, y, obstacle count, then the obstacles (zero padded)."""
        obs = np.zeros((max_obstacles, 4))
        obs[: len(self.obstacles)] = self.obstacles
        return np.concatenate([[*self.target, len(self.obstacles)], obs.reshape(-1)])

    @staticmethod
    def from_vector(scenario: str, v: np.ndarray) -> Task:
        n = int(round(v[2]))
        return Task(scenario, (float(v[0]), float(v[1])), np.asarray(v[3:], dtype=np.float64).reshape(-1, 4)[:n])


# --- tool prior --------------------------------------------------------------------------------
@dataclass(frozen=True)
class ToolPrior:
    """The generic tool distribution (uniform in each range; half sticks, half hooks)."""

    length: tuple[float, float] = (0.3, 1.0)
    width: tuple[float, float] = (0.03, 0.16)
    hook_length: tuple[float, float] = (0.12, 0.35)
    hook_angle_deg: tuple[float, float] = (70.0, 120.0)  # magnitude; the side is random
    thickness: float = 0.05

    def sample(self, rng: np.random.Generator, kind: str | None = None) -> ToolParams:
        kind = kind or (HOOK if rng.random() < 0.5 else STICK)
        color = tuple(float(c) for c in rng.uniform(0.15, 0.95, 3))
        length = float(rng.uniform(*self.length))
        width = float(rng.uniform(*self.width))
        if kind == STICK:
            return ToolParams(STICK, length, width, thickness=self.thickness, color=color)
        angle = float(rng.uniform(*self.hook_angle_deg)) * (1 if rng.random() < 0.5 else -1)
        return ToolParams(HOOK, length, width, float(rng.uniform(*self.hook_length)), angle, self.thickness, color)

    def clip(self, p: ToolParams) -> ToolParams:
        """The same tool with every dimension inside the prior's ranges (proposals stay in the support)."""
        length = float(np.clip(p.length, *self.length))
        width = float(np.clip(p.width, *self.width))
        if p.kind == STICK:
            return ToolParams(STICK, length, width, thickness=self.thickness, color=p.color)
        hl = float(np.clip(p.hook_length, *self.hook_length))
        ang = float(np.clip(abs(p.hook_angle_deg), *self.hook_angle_deg)) * (1 if p.hook_angle_deg >= 0 else -1)
        return ToolParams(HOOK, length, width, hl, ang, self.thickness, p.color)


# --- scenario types ----------------------------------------------------------------------------
def _side_wall(x0: float, x1: float, y0: float, y1: float) -> list[float]:
    return [min(x0, x1), y0, max(x0, x1), y1]


def _sample_reach(rng: np.random.Generator) -> Task:
    return Task("A", (float(rng.uniform(-0.4, 0.4)), float(rng.uniform(0.3, 1.1))), np.zeros((0, 4)))


def _propose_reach(task: Task, rng: np.random.Generator, prior: ToolPrior) -> ToolParams:
    p = prior.sample(rng)
    return prior.clip(
        ToolParams(
            p.kind,
            task.target[1] + float(rng.uniform(-0.05, 0.25)),
            p.width,
            p.hook_length,
            p.hook_angle_deg,
            p.thickness,
            p.color,
        )
    )


def _sample_gap(rng: np.random.Generator) -> Task:
    y0 = float(rng.uniform(0.25, 0.6))
    y1 = y0 + float(rng.uniform(0.08, 0.2))
    g = float(rng.uniform(0.07, 0.22))
    xg = float(rng.uniform(-0.3, 0.3))
    obstacles = np.array([[-SIDE_X, y0, xg - g / 2, y1], [xg + g / 2, y0, SIDE_X, y1]])
    target = (xg + float(rng.uniform(-0.03, 0.03)), y1 + float(rng.uniform(0.06, 0.3)))
    return Task("B", target, obstacles)


def _gap_width(task: Task) -> float:
    return float(task.obstacles[1, 0] - task.obstacles[0, 2])


def _propose_gap(task: Task, rng: np.random.Generator, prior: ToolPrior) -> ToolParams:
    p = prior.sample(rng, STICK)
    width = _gap_width(task) - float(rng.uniform(-0.01, 0.05))
    return prior.clip(
        ToolParams(STICK, task.target[1] + float(rng.uniform(-0.05, 0.25)), width, color=p.color, thickness=p.thickness)
    )


def _block(rng: np.random.Generator, x_t: float, y_t: float) -> tuple[float, float, float]:
    """Half width a of the block under the target, its bottom and top y."""
    a = float(rng.uniform(0.1, 0.22))
    top = y_t - TARGET_RADIUS - float(rng.uniform(0.03, 0.07))
    bottom = float(rng.uniform(0.12, 0.25))
    return a, bottom, top


def _sample_corner(rng: np.random.Generator) -> Task:
    x_t, y_t = float(rng.uniform(-0.2, 0.2)), float(rng.uniform(0.55, 1.0))
    a, bottom, top = _block(rng, x_t, y_t)
    return Task("C", (x_t, y_t), np.array([[x_t - a, bottom, x_t + a, top]]))


def _propose_hook(task: Task, rng: np.random.Generator, prior: ToolPrior, side: float, reach: float) -> ToolParams:
    """A hook coming up the ``side`` (+1 right, -1 left) of the block and pointing back to the target."""
    p = prior.sample(rng, HOOK)
    angle = float(rng.uniform(75, 105)) * -side  # on the right side the hook must point left
    return prior.clip(
        ToolParams(
            HOOK,
            task.target[1] + float(rng.uniform(-0.04, 0.06)),
            p.width,
            reach + float(rng.uniform(0.0, 0.15)),
            angle,
            p.thickness,
            p.color,
        )
    )


def _propose_corner(task: Task, rng: np.random.Generator, prior: ToolPrior) -> ToolParams:
    block = task.obstacles[0]
    a = (block[2] - block[0]) / 2
    return _propose_hook(task, rng, prior, 1.0 if rng.random() < 0.5 else -1.0, a + 0.06)


def _sample_pocket(rng: np.random.Generator) -> Task:
    x_t, y_t = float(rng.uniform(-0.2, 0.2)), float(rng.uniform(0.55, 1.0))
    a, bottom, top = _block(rng, x_t, y_t)
    side = 1.0 if rng.random() < 0.5 else -1.0  # the open side
    block = _side_wall(x_t + side * a, -side * SIDE_X, bottom, top)
    return Task("D", (x_t, y_t), np.array([block]))


def _open_side(task: Task) -> float:
    block = task.obstacles[0]
    return 1.0 if block[0] <= -SIDE_X + 1e-9 else -1.0


def _propose_pocket(task: Task, rng: np.random.Generator, prior: ToolPrior) -> ToolParams:
    side = _open_side(task)
    edge = task.obstacles[0][2] if side > 0 else task.obstacles[0][0]
    return _propose_hook(task, rng, prior, side, abs(edge - task.target[0]) + 0.06)


def _sample_pocket_gap(rng: np.random.Generator) -> Task:
    base = _sample_pocket(rng)
    side = _open_side(base)
    block = base.obstacles[0]
    edge = block[2] if side > 0 else block[0]
    g = float(rng.uniform(0.08, 0.22))
    wall_top = base.target[1] - float(rng.uniform(0.15, 0.25))
    wall = _side_wall(edge + side * g, side * SIDE_X, float(rng.uniform(0.1, 0.2)), wall_top)
    return Task("E", base.target, np.array([block, wall]))


def _propose_pocket_gap(task: Task, rng: np.random.Generator, prior: ToolPrior) -> ToolParams:
    p = _propose_pocket(task, rng, prior)
    g = (
        abs(task.obstacles[1][0] - task.obstacles[0][2])
        if _open_side(task) > 0
        else abs(task.obstacles[0][0] - task.obstacles[1][2])
    )
    width = g - float(rng.uniform(-0.01, 0.05))
    return prior.clip(ToolParams(HOOK, p.length, width, p.hook_length, p.hook_angle_deg, p.thickness, p.color))


@dataclass(frozen=True)
class ScenarioType:
    """One scenario type: what it constrains, a task sampler and a tool proposal likely to solve it."""

    name: str
    title: str
    constrains: str
    sample: Callable[[np.random.Generator], Task]
    propose: Callable[[Task, np.random.Generator, ToolPrior], ToolParams]


SCENARIOS: dict[str, ScenarioType] = {
    "A": ScenarioType("A", "reach", "length", _sample_reach, _propose_reach),
    "B": ScenarioType("B", "gap", "width", _sample_gap, _propose_gap),
    "C": ScenarioType("C", "corner", "shape", _sample_corner, _propose_corner),
    "D": ScenarioType("D", "pocket", "orientation", _sample_pocket, _propose_pocket),
    "E": ScenarioType(
        "E",
        "pocket_gap",
        "width, shape and orientation (held out of training)",
        _sample_pocket_gap,
        _propose_pocket_gap,
    ),
}
TRAIN_SCENARIOS = ("A", "B", "C", "D")  # E is held out: test split only


def scenario(name: str) -> ScenarioType:
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario type {name!r}; known: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


# --- task image --------------------------------------------------------------------------------
def _grid(res: int, supersample: int) -> tuple[np.ndarray, np.ndarray]:
    (x0, x1), (y0, y1) = IMAGE_EXTENT
    n = res * supersample
    xs = x0 + (np.arange(n) + 0.5) * (x1 - x0) / n
    ys = y1 - (np.arange(n) + 0.5) * (y1 - y0) / n  # row 0 is the far end
    return np.meshgrid(xs, ys)


def task_image(task: Task, res: int = 64, supersample: int = 4) -> np.ndarray:
    """Top-down task image (res, res, 3) uint8: white table, red boundary, blue obstacles, green target.

    Row 0 is the far end of the workspace (y = 1.4 m), the robot is below the image's bottom edge.
    Drawn at ``supersample`` x the resolution and averaged, so edges inside a pixel show as blends.
    """
    x, y = _grid(res, supersample)
    img = np.ones(x.shape + (3,))
    hw = LINE_WIDTH / 2
    lines = ((np.abs(y - BOUNDARY_Y) <= hw) & (np.abs(x) <= SIDE_X + hw)) | (
        (np.abs(np.abs(x) - SIDE_X) <= hw) & (y >= BOUNDARY_Y - hw) & (y <= FAR_Y)
    )
    img[lines] = RED
    for x0, y0, x1, y1 in task.obstacles:
        img[(x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)] = BLUE
    tx, ty = task.target
    img[(x - tx) ** 2 + (y - ty) ** 2 <= task.target_radius**2] = GREEN
    img = img.reshape(res, supersample, res, supersample, 3).mean((1, 3))
    return (img * 255).round().astype(np.uint8)


def world_to_pixel(points: np.ndarray, res: int) -> np.ndarray:
    """Task-frame points (N, 2) -> (col, row) pixel coordinates of the task image (for drawing overlays)."""
    (x0, x1), (y0, y1) = IMAGE_EXTENT
    p = np.asarray(points, dtype=np.float64)
    return np.stack([(p[:, 0] - x0) / (x1 - x0) * res - 0.5, (y1 - p[:, 1]) / (y1 - y0) * res - 0.5], -1)
