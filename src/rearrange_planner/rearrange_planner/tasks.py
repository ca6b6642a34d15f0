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

from workcell.errors import ConfigError

TEST_SEED_BASE = 2_000_000  # docs/ARCHITECTURE.md: test split seeds [2e6, 3e6)
TASK_SEED_BLOCK = 10_000  # each task's layout seeds: TEST_SEED_BASE + task.seed_offset + [0, 10000)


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
        if not 0 <= index < TASK_SEED_BLOCK // 2:
            raise ConfigError(f"episode index must be in [0, {TASK_SEED_BLOCK // 2}), got {index}")
        return TEST_SEED_BASE + self.seed_offset + 2 * index

    @staticmethod
    def layout_seeds(seed: int) -> tuple[int, int]:
        """(goal layout seed, start layout seed) of an episode seed: seed and seed + 1, both in the task's block."""
        return seed, seed + 1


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
