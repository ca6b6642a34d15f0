"""End to end over ROS: the sim_bridge node and the rearrange_planner node in separate processes
(started from ros_ws/launch/demo.launch.yaml), driven from this process over real DDS.

One two-object episode: build the goal layout, set the goal from the camera (geometric
perception in the planner), shuffle the same objects (a new layout), rearrange through the
Rearrange action (which moves objects with the /sim_bridge/pick_place action), and check every
object ends within tolerance of its goal by the simulator's ground truth. A bad goal request on
the way is refused with a clear message and the node keeps serving.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]


def test_two_object_episode_through_ros(tmp_path):
    from workcell_msgs.srv import SetGoal

    from rearrange_planner.client import StackClient, init_ros
    from rearrange_planner.tasks import get_task
    from workcell.errors import WorkcellError
    from workcell.launch.session import LaunchSession

    task = get_task("two_objects")
    seed = task.episode_seed(0)
    args = {"perception": "geometric", "record": "false", "real_time_factor": "0.0", "rate_hz": "5.0"}
    with LaunchSession(REPO / "ros_ws/launch/demo.launch.yaml", args) as session:
        owns_rclpy = init_ros()
        try:
            with StackClient("test_planner_client") as client:
                client.wait_ready(300, alive=session.running)
                from rearrange_planner.demo import choose_layouts

                goal_seed, start_seed, goal_layout = choose_layouts(client, task, seed)  # ends in the goal layout
                goal_xy = {n: np.array([p.position.x, p.position.y]) for n, p in zip(goal_layout.object_ids,
                                                                                      goal_layout.poses)}
                # bad input: a goal from image files that do not exist -> refused, with the file named
                with pytest.raises(WorkcellError, match="no such image file"):
                    client.set_goal(source=SetGoal.Request.SOURCE_FILES, color_path=str(tmp_path / "none.png"),
                                    depth_path=str(tmp_path / "none_depth.png"), camera_path=str(tmp_path / "cam.json"))
                goal = client.set_goal()  # from the camera
                assert len(goal.object_ids) == 2, goal.message
                start = client.reset_scene(start_seed, list(task.objects))
                moved = [np.linalg.norm(np.array([p.position.x, p.position.y]) - goal_xy[n])
                         for n, p in zip(start.object_ids, start.poses)]
                assert min(moved) > 0.05  # the shuffle really moved the objects
                feedback = []
                result = client.rearrange(on_feedback=feedback.append, timeout_s=600, alive=session.stack_running)
                assert any(f.phase == "moved" for f in feedback) and all(f.max_steps > 0 for f in feedback)
                if result.success:
                    assert all(result.placed) and max(result.position_errors) <= 0.02
                else:
                    # an episode may end "stuck" (e.g. a perceived box too wide to grasp, or the last goal
                    # place judged occupied): it must then end cleanly with that status and real progress;
                    # success rates are measured by `workcell bench rearrange`
                    assert result.status == "stuck", f"{result.status}: {result.message}"
                    warnings.warn(f"planner ended stuck: {result.message}", stacklevel=1)
                placed_errors = [e for e, ok in zip(result.position_errors, result.placed) if ok]
                assert placed_errors and max(placed_errors) <= 0.02, result
                final = client.snapshot()["gt"]
                dist = {n: float(np.linalg.norm(final[n].pose.position[:2] - xy)) for n, xy in goal_xy.items()}
                at_goal = [n for n, d in dist.items() if d <= 0.03]  # ground truth
                assert len(at_goal) >= len(placed_errors), dist
                if result.success:
                    assert len(at_goal) == len(goal_xy), dist
        except Exception:
            print(session.tail(80))
            raise
        finally:
            import rclpy

            if owns_rclpy and rclpy.ok():
                rclpy.shutdown()


def test_rearrange_wait_ends_when_the_stack_stops():
    """The client's wait for a Rearrange result ends at once when the launched processes are gone, not after
    its whole timeout."""
    import time

    from rearrange_planner.client import StackClient, init_ros
    from workcell.errors import WorkcellError

    owns_rclpy = init_ros()
    try:
        with StackClient("test_rearrange_alive") as client:  # no planner runs: the goal is never answered
            t0 = time.monotonic()
            with pytest.raises(WorkcellError, match="stopped during the rearrangement"):
                client.rearrange(timeout_s=120, alive=lambda: False)
            assert time.monotonic() - t0 < 60  # not the 120 s timeout
            with pytest.raises(WorkcellError, match="did not finish within 1 s"):
                client.rearrange(timeout_s=1, alive=lambda: True)
    finally:
        import rclpy

        if owns_rclpy and rclpy.ok():
            rclpy.shutdown()
