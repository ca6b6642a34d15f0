"""Registry of rearrangement tasks (thesis ch. 4.4.3: two, three and four objects).

As in the thesis, each task uses one fixed group of objects, spawned in different random
locations for every scenario: a scenario (episode) seed gives the goal layout and the start
layout. Seeds of evaluation episodes come from the test range [2e6, 3e6) of
docs/ARCHITECTURE.md, disjoint from every training seed; each task has its own block.

Each task comes with a scripted oracle (`oracle_perception`, in rearrange_planner.sim): the
planner fed with ground-truth poses and identities, so planner errors and perception errors
can be told apart (ravens' habit: a scripted oracle per task). The registry parametrises the
tests and the benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from workcell.errors import ConfigError
from workcell.records import ObjectState

if TYPE_CHECKING:
    from rearrange_planner.config import PlannerConfig

TEST_SEED_BASE = 2_000_000  # docs/ARCHITECTURE.md: test split seeds [2e6, 3e6)
TASK_SEED_BLOCK = 10_000  # each task's layout seeds: TEST_SEED_BASE + task.seed_offset + [0, 10000)
MAX_EPISODES = 100  # episode indices [0, 100): seeds offset + 2 i (goal) and + 1 (start)
LAYOUT_ATTEMPTS = TASK_SEED_BLOCK // (2 * MAX_EPISODES)  # replacement layouts per episode (50)
# (with 4 objects about 1 random layout in 5 is graspable: goal and start are searched separately,
# so an episode fails to find its pair with probability about 2 x 0.8^50, i.e. never in practice)


@dataclass(frozen=True)
class TaskSpec:
    """One rearrangement task.

    name: registry key. objects: the fixed group of catalogue objects (graspable by the
    top-down grasp, visually distinct). seed_offset: start of this task's seed block within
    the test range. description: one line for reports.
    """

    name: str
    objects: tuple[str, ...]
    seed_offset: int
    description: str

    @property
    def n_objects(self) -> int:
        return len(self.objects)

    def episode_seed(self, index: int) -> int:
        """Seed of the index-th evaluation episode (held-out: in the test range, unique per task)."""
        if not 0 <= index < MAX_EPISODES:
            raise ConfigError(f"episode index must be in [0, {MAX_EPISODES}), got {index}")
        return TEST_SEED_BASE + self.seed_offset + 2 * index

    @staticmethod
    def layout_seeds(seed: int, attempt: int = 0) -> tuple[int, int]:
        """(goal layout seed, start layout seed) of an episode seed; ``attempt`` k > 0 gives the
        k-th replacement seeds (for a layout that is not graspable), still in the task's seed block.
        The goal and the start layout take the first graspable of their own replacements."""
        if not 0 <= attempt < LAYOUT_ATTEMPTS:
            raise ConfigError(f"layout attempt must be in [0, {LAYOUT_ATTEMPTS}), got {attempt}")
        return seed + 2 * MAX_EPISODES * attempt, seed + 2 * MAX_EPISODES * attempt + 1


# Objects low enough (<= 0.10 m) to be carried over the others by the top-down pick-and-place
# (it lifts the object about 0.12 m) and narrow enough for the gripper; distinct in colour/texture.
TASKS: dict[str, TaskSpec] = {
    t.name: t
    for t in [
        TaskSpec("two_objects", ("potted_meat_can", "tomato_soup_can"), 100_000,
                 "two objects (a blue box-shaped can and a red soup can)"),
        TaskSpec("three_objects", ("potted_meat_can", "tomato_soup_can", "pudding_box"), 200_000,
                 "three objects (two boxes and a can)"),
        TaskSpec("four_objects", ("potted_meat_can", "tomato_soup_can", "pudding_box", "foam_brick"), 300_000,
                 "four objects (three boxes and a can)"),
    ]
}


def layout_graspable(states: list[ObjectState], config: PlannerConfig | None = None) -> bool:
    """Whether the open gripper can reach every object of a layout from above (no neighbour in the
    hand's way). The simulator spaces objects by their footprints only, so a few layouts put two
    objects so close that neither can be picked (a deadlock no pick-and-place policy can break);
    such layouts are replaced by the next seed pair, as a scenario generator would."""
    from rearrange_planner.config import PlannerConfig
    from rearrange_planner.policy import pick_blockers
    from rearrange_planner.records import SceneObject

    cfg = config or PlannerConfig()
    objs = [SceneObject.from_state(s, np.zeros(1, np.float32)) for s in states]
    return all(not pick_blockers(i, objs, cfg) for i in range(len(objs)))


def task_for_objects(n: int) -> TaskSpec:
    """The registered task with ``n`` objects."""
    for t in TASKS.values():
        if t.n_objects == n:
            return t
    have = sorted(t.n_objects for t in TASKS.values())
    raise ConfigError(f"no rearrangement task with {n} objects; tasks have {have} objects")


def get_task(name: str) -> TaskSpec:
    if name not in TASKS:
        raise ConfigError(f"unknown task {name!r}; known: {', '.join(TASKS)}")
    return TASKS[name]
