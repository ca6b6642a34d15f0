"""The planner in-process against the real simulator (sim_bridge.core, pybullet): one episode
with the scripted oracle and one with the geometric perception pipeline, scored by ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from rearrange_planner.config import PlannerConfig
from rearrange_planner.tasks import LAYOUT_ATTEMPTS, MAX_EPISODES, TASKS, TEST_SEED_BASE, get_task, task_for_objects
from workcell.errors import ConfigError

pytest.importorskip("pybullet")


def test_task_registry_seeds_are_held_out_and_disjoint():
    seen: set[int] = set()
    for task in TASKS.values():
        seeds = set()
        for i in (0, 1, MAX_EPISODES - 1):
            for attempt in (0, 1, LAYOUT_ATTEMPTS - 1):
                goal_seed, start_seed = task.layout_seeds(task.episode_seed(i), attempt)
                assert goal_seed not in seeds and start_seed not in seeds
                seeds |= {goal_seed, start_seed}
        assert all(TEST_SEED_BASE <= s < 3_000_000 for s in seeds)  # the test split, never training seeds
        assert not seeds & seen
        seen |= seeds
    assert [task_for_objects(n).n_objects for n in (2, 3, 4)] == [2, 3, 4]
    with pytest.raises(ConfigError):
        task_for_objects(7)
    with pytest.raises(ConfigError):
        get_task("five_objects")


def test_ungraspable_layouts_are_detected():
    from rearrange_planner.tasks import layout_graspable
    from workcell.geometry import quaternion_from_yaw
    from workcell.records import ObjectState, Pose

    def st(name, x, y, size=(0.035, 0.11, 0.089)):
        return ObjectState(name, name, Pose(np.array([x, y, size[2] / 2]), quaternion_from_yaw(0.0)), np.array(size), 1)

    # two narrow boxes side by side along x (the fingers close along x): the hand cannot get in
    assert not layout_graspable([st("a", 0.0, 0.0), st("b", 0.12, 0.0)])
    assert layout_graspable([st("a", 0.0, 0.0), st("b", 0.0, 0.2)])


@pytest.fixture(scope="module")
def workcell():
    from sim_bridge.core import SimConfig, Workcell

    with Workcell(SimConfig()) as wc:
        yield wc


def _check(ep, tol_m: float) -> None:
    assert ep.result.status == "done", ep.result.message
    assert len(ep.objects) == 2
    for o in ep.objects:
        assert o.on_table
        assert o.error_m <= tol_m, f"{o.name} ended {o.error_m:.3f} m from its goal"
    assert 1 <= len(ep.result.steps) <= PlannerConfig().step_budget(2)


def test_oracle_episode_puts_every_object_at_its_goal(workcell):
    from rearrange_planner.sim import run_episode

    task = get_task("two_objects")
    ep = run_episode(workcell, task, task.episode_seed(0), "oracle", PlannerConfig())
    _check(ep, 0.02)
    # the start layout really differed from the goal: something had to move
    assert all(s.outcome.success for s in ep.result.steps)


def test_geometric_perception_episode(workcell):
    from rearrange_planner.sim import run_episode
    from workcell.pipelines import make_pipeline

    task = get_task("two_objects")
    ep = run_episode(workcell, task, task.episode_seed(0), "geometric", PlannerConfig(), make_pipeline("geometric"))
    _check(ep, 0.03)
    # the goal was parsed from the camera frame: one perceived goal object per real object
    assert ep.result.final_match is not None and len(ep.result.final_match.matches) == 2


def test_every_four_object_episode_finds_graspable_layouts():
    """With 4 objects about 1 random layout in 5 is graspable; goal and start are searched
    separately among 50 replacements each (8 of 20 benchmark episodes once found no pair in 10)."""
    from rearrange_planner.config import PlannerConfig
    from rearrange_planner.sim import choose_layouts
    from rearrange_planner.tasks import layout_graspable
    from sim_bridge.core import SimConfig, Workcell

    task, cfg = task_for_objects(4), PlannerConfig()
    with Workcell(SimConfig()) as wc:
        for i in (1, 4, 7, 11):  # episodes that found no pair before
            goal_seed, start_seed = choose_layouts(wc, task, task.episode_seed(i), cfg)
            for s in (goal_seed, start_seed):
                assert layout_graspable(wc.reset(seed=s, names=list(task.objects)), cfg)


def test_rearrange_failures_tallies_failed_steps_and_endings(tmp_path):
    """benchmarks/rearrange_failures.py: failed steps counted by reason, endings other than done by message, per task;
    a perception without a row is refused."""
    import importlib.util
    import json
    from pathlib import Path

    import pytest

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "rearrange_failures.py"
    spec = importlib.util.spec_from_file_location("rearrange_failures", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    eps = [{"status": "done", "message": "every matched object is at its goal",
            "steps": ["place 1: ok", "place 2: failed grasp_missed (x)", "place 2: ok"]},
           {"status": "stuck", "message": "no buffer place is free",
            "steps": ["buffer 3: failed collision (y)", "place 4: failed grasp_missed (x)"]}]
    result = {"rows": [{"perception": "dreamup3d", "tasks": {"two_objects": {"per_episode": eps}}}]}
    src = tmp_path / "r.json"
    src.write_text(json.dumps(result))
    assert mod.main([str(src), "--out", str(tmp_path / "f")]) == 0
    t = json.loads((tmp_path / "f.json").read_text())["tasks"]["two_objects"]
    assert t["failed_steps"] == {"grasp_missed (x)": 2, "collision (y)": 1}
    assert t["endings"] == {"stuck: no buffer place is free": 1} and t["episodes"] == {"all": 2}
    assert "| grasp_missed (x) | 2 |" in (tmp_path / "f.md").read_text()
    with pytest.raises(SystemExit):
        mod.main([str(src), "--perception", "apex", "--out", str(tmp_path / "g")])
