"""`workcell action send` against a real PickPlace action server (this process) over DDS."""

from __future__ import annotations

import subprocess
import time

import pytest

from workcell.env import apply_ros_environment, ros_environment
from workcell.launch.session import workcell_executable


@pytest.mark.ros
def test_action_send_prints_feedback_and_result() -> None:
    import rclpy
    from rclpy.action import ActionServer
    from rclpy.executors import SingleThreadedExecutor
    from workcell_msgs.action import PickPlace

    apply_ros_environment()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    goals: list = []
    try:
        node = rclpy.create_node("fake_pick_place", context=ctx)

        def execute(handle):  # noqa: ANN001, ANN202
            goals.append(handle.request)
            handle.publish_feedback(PickPlace.Feedback(phase="grasp", progress=0.5))
            handle.succeed()
            r = PickPlace.Result(success=True, message=f"placed {handle.request.object_id}")
            r.position_error = 0.004
            return r

        server = ActionServer(node, PickPlace, "/actiontest/pick_place", execute)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        cli = subprocess.Popen(
            [workcell_executable(), "action", "send", "/actiontest/pick_place",
             "{object_id: mug, place_pose: {position: {x: 0.1, y: -0.2}}}", "--feedback", "--wait", "30"],
            env=ros_environment(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        deadline = time.monotonic() + 90
        while cli.poll() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        out, err = cli.communicate(timeout=30)
        server.destroy()
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert cli.returncode == 0, out + err
    assert goals and goals[0].object_id == "mug" and goals[0].place_pose.position.x == pytest.approx(0.1)
    assert "goal accepted" in out and "phase: 'grasp'" in out
    assert "result (succeeded):" in out and "message: 'placed mug'" in out and "position_error: 0.004" in out


SERVER_THAT_NEVER_FINISHES = """
import time, rclpy
from rclpy.action import ActionServer
from workcell_msgs.action import PickPlace
rclpy.init()
node = rclpy.create_node("stuck_pick_place")
def execute(handle):
    print("executing", flush=True)
    while True:
        time.sleep(1.0)
ActionServer(node, PickPlace, "/actiontest/stuck_pick_place", execute)
rclpy.spin(node)
"""


@pytest.mark.ros
def test_action_send_fails_when_its_server_dies_mid_goal() -> None:
    """The server is SIGKILLed after accepting the goal: the command says so and exits 1, long before its
    --timeout, instead of waiting for a result that never comes."""
    import sys

    server = subprocess.Popen([sys.executable, "-c", SERVER_THAT_NEVER_FINISHES], env=ros_environment(),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    cli = None
    try:
        cli = subprocess.Popen(
            [workcell_executable(), "action", "send", "/actiontest/stuck_pick_place", "workcell_msgs/action/PickPlace",
             "{object_id: mug}", "--wait", "60", "--timeout", "600"],
            env=ros_environment(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        assert server.stdout is not None
        line = server.stdout.readline()  # blocks until the goal runs
        assert "executing" in line, line
        server.kill()
        out, err = cli.communicate(timeout=120)  # a guard against a hang, not a timing bar
    finally:
        server.kill()
        if cli is not None and cli.poll() is None:
            cli.kill()
    assert cli.returncode == 1, out + err
    assert "goal accepted" in out
    assert "went away during the goal" in err
