"""Fault injection across the running stack: processes killed with SIGKILL and started again.

Every process is started as a user starts it (``workcell run``, ``workcell record``) and talks over real DDS;
this process injects the fault and watches topics, /diagnostics and the logs. Each test's docstring states what
must hold after its fault (docs/reliability.md lists them all)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from faults_support import (
    BIN,
    CHECKPOINT,
    CONFIG,
    Probe,
    Proc,
    dreamup3d,
    is_stale,
    sim_bridge,
    wait_until,
    workcell_run,
)

from workcell import constants as C

pytestmark = [pytest.mark.ros, pytest.mark.faults]


def test_sim_bridge_killed_and_restarted_under_perception_and_recorder(tmp_path: Path) -> None:
    """sim_bridge (the camera) is SIGKILLed while DreamUp3D perception and the recorder run, then started again.
    After it: perception reports stale input on /diagnostics within 2 s of the kill, publishes objects again within
    5 s of the first new frame, and its process never exits; the recorder keeps running and its bag (read with
    rosbags) holds camera frames and perception output from both sides of the gap."""
    if not CHECKPOINT.exists():
        pytest.skip(f"{CHECKPOINT} is not shipped")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Detection3DArray

    probe = Probe("fault_probe_sim_kill")
    probe.watch(C.TOPIC_COLOR_IMAGE, Image)
    probe.watch(C.TOPIC_PERCEPTION_OBJECTS, Detection3DArray)
    bag = tmp_path / "bag"
    perception = dreamup3d(tmp_path / "perception.log")
    rec = Proc(
        [
            str(BIN / "workcell"),
            "record",
            "-o",
            str(bag),
            C.TOPIC_COLOR_IMAGE,
            C.TOPIC_PERCEPTION_OBJECTS,
            "--stats-period",
            "0",
        ],
        tmp_path / "rec.log",
    )
    sim = sim_bridge(tmp_path / "sim_1.log")
    procs = [perception, rec]
    try:
        wait_until(lambda: probe.count(C.TOPIC_PERCEPTION_OBJECTS) >= 3, 240, "perception publishes", sim, *procs)
        sim.kill()
        t_kill, wall_kill = time.monotonic(), time.time_ns()
        t_stale = wait_until(
            lambda: any(is_stale(s) for s in probe.statuses("dreamup3d", after=t_kill)),
            30,
            "perception reports stale input",
            *procs,
        )
        stale = next(s for s in probe.statuses("dreamup3d", after=t_kill) if is_stale(s))
        assert stale[0] - t_kill <= 2.0, f"stale input reported {stale[0] - t_kill:.1f} s after the kill: {stale}"
        n_before = probe.count(C.TOPIC_PERCEPTION_OBJECTS)
        time.sleep(max(0.0, t_stale + 1.0 - time.monotonic()))  # a real gap in the bag
        sim = sim_bridge(tmp_path / "sim_2.log")
        t_new = wait_until(
            lambda: probe.first_after(C.TOPIC_COLOR_IMAGE, t_stale) is not None,
            180,
            "the restarted sim_bridge publishes frames",
            sim,
            *procs,
        )
        wall_new = time.time_ns()
        t_new = probe.first_after(C.TOPIC_COLOR_IMAGE, t_stale) or t_new
        wait_until(
            lambda: probe.first_after(C.TOPIC_PERCEPTION_OBJECTS, t_new) is not None,
            30,
            "perception publishes again",
            sim,
            *procs,
        )
        first_out = probe.first_after(C.TOPIC_PERCEPTION_OBJECTS, t_new)
        assert first_out - t_new <= 5.0, f"perception published again {first_out - t_new:.1f} s after the new frames"
        assert probe.count(C.TOPIC_PERCEPTION_OBJECTS) > n_before
        wait_until(
            lambda: any(not is_stale(s) for s in probe.statuses("dreamup3d", after=first_out)),
            10,
            "the stale warning ends",
            *procs,
        )
        assert perception.alive() and rec.alive()
    finally:
        probe.close()
        sim.stop()
        rc_perception = perception.stop()
        rc_rec = rec.stop()
    assert rc_rec == 0, rec.tail()
    assert "Traceback" not in perception.text(), perception.tail(60)
    assert rc_perception == 0, perception.tail()

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        stamps: dict[str, list[int]] = {}
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            stamps.setdefault(conn.topic, []).append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    for topic in (C.TOPIC_COLOR_IMAGE, C.TOPIC_PERCEPTION_OBJECTS):
        got = stamps.get(topic, [])
        assert any(s < wall_kill for s in got) and any(s > wall_new - 10**9 for s in got), (topic, len(got))
        assert not any(wall_kill < s < wall_new - 2 * 10**9 for s in got)  # and the gap is a gap


def test_planner_requests_fail_clearly_while_its_perception_is_down(tmp_path: Path) -> None:
    """The planner perceives in-process: its perception is its own process (pipeline ``geometric`` here) fed by the
    camera (sim_bridge). SIGKILL the planner: the next set_goal fails with a WorkcellError that names the service
    and says its server is gone (not a timeout, not a hang); after a restart set_goal succeeds. SIGKILL the camera:
    set_goal fails with the planner's reason (no frame within its ``frame_timeout_s``); after the camera's restart
    it succeeds again."""
    from rearrange_planner.client import StackClient, init_ros
    from workcell.errors import WorkcellError

    def planner(n: int) -> Proc:
        return workcell_run(
            "rearrange_planner",
            "rearrange_planner",
            {"perception": "geometric", "frame_timeout_s": 3.0},
            tmp_path / f"planner_{n}.log",
            CONFIG / "rearrange_planner.yaml",
        )

    sim = sim_bridge(tmp_path / "sim_1.log", resolution="640x480", rate_hz=3.0)
    plan = planner(1)
    owns_rclpy = init_ros()
    try:
        with StackClient("fault_planner_client") as client:
            client.wait_ready(300, alive=lambda: sim.alive() and plan.alive())
            assert client.set_goal(timeout_s=60).object_ids

            plan.kill()
            t0 = time.monotonic()
            with pytest.raises(WorkcellError, match=r"/rearrange_planner/set_goal.*(went away|no server offers)"):
                client.set_goal(timeout_s=120)
            assert time.monotonic() - t0 < 120
            plan = planner(2)
            client.wait_ready(300, alive=lambda: sim.alive() and plan.alive())
            assert client.set_goal(timeout_s=60).object_ids

            sim.kill()
            with pytest.raises(WorkcellError, match=r"set_goal failed: no synchronised colour .* within 3 s"):
                client.set_goal(timeout_s=60)
            assert plan.alive()
            sim = sim_bridge(tmp_path / "sim_2.log", resolution="640x480", rate_hz=3.0)
            client.latest.pop(C.TOPIC_COLOR_IMAGE, None)
            client.wait_ready(300, alive=lambda: sim.alive() and plan.alive())
            assert client.set_goal(timeout_s=60).object_ids
            assert plan.alive()
    except Exception:
        print(sim.tail(), plan.tail())
        raise
    finally:
        import rclpy

        if owns_rclpy and rclpy.ok():
            rclpy.shutdown()
        plan.stop()
        sim.stop()
    assert "Traceback" not in plan.text(), plan.tail(60)


def test_pick_place_server_killed_mid_goal(tmp_path: Path) -> None:
    """sim_bridge, the PickPlace action server, is SIGKILLed while it runs a goal of the planner's PickPlace client:
    the client returns a failed outcome (``aborted``, the server went away) well within its timeout and does not
    hang on the result that never comes."""
    from workcell_msgs.srv import ResetScene

    from rearrange_planner.records import PickPlaceRequest
    from rearrange_planner.ros_io import PickPlaceClient
    from workcell.geometry import quaternion_from_yaw
    from workcell.records import Pose
    from workcell.ros.conversions import msg_to_pose

    sim = sim_bridge(tmp_path / "sim.log", object_count=2)
    probe = Probe("fault_probe_pick_place")
    try:
        cli = probe.node.create_client(ResetScene, C.SERVICE_RESET_SCENE)
        wait_until(cli.service_is_ready, 180, "sim_bridge serves reset_scene", sim)
        fut = cli.call_async(ResetScene.Request(seed=7, object_names=["sugar_box", "tomato_soup_can"]))
        wait_until(fut.done, 60, "reset_scene answers", sim)
        res = fut.result()
        assert res.success, res.message
        phases: list[str] = []
        timeout_s = 120.0
        client = PickPlaceClient(
            probe.node, timeout_s=timeout_s, send_object_id=True, on_feedback=lambda phase, _p: phases.append(phase)
        )
        other = msg_to_pose(res.poses[1])
        size = np.array([res.sizes[0].x, res.sizes[0].y, res.sizes[0].z])
        request = PickPlaceRequest(
            object_id="sugar_box",
            pick_pose=msg_to_pose(res.poses[0]),
            object_size=size,
            place_pose=Pose(np.array([0.0, -0.15, 0.0]), quaternion_from_yaw(0.3)),
            obstacles=[(other, np.array([res.sizes[1].x, res.sizes[1].y, res.sizes[1].z]))],
        )
        box: dict = {}
        worker = threading.Thread(target=lambda: box.__setitem__("outcome", client(request)), daemon=True)
        worker.start()
        wait_until(lambda: phases, 120, "the PickPlace goal runs (feedback)", sim)
        sim.kill()
        t_kill = time.monotonic()
        worker.join(timeout_s + 30)
        assert not worker.is_alive(), "the PickPlace client hangs after its server died"
        elapsed = time.monotonic() - t_kill
        outcome = box["outcome"]
        assert not outcome.success and outcome.failure == "aborted", outcome
        assert "went away" in outcome.message, outcome
        assert elapsed < timeout_s, elapsed
    finally:
        probe.close()
        sim.stop()
