"""The robot's joint state at a frame's stamp from the joint-state messages around it (workcell.ros.joint_states)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sensor_msgs")

from sensor_msgs.msg import JointState  # noqa: E402

from workcell.constants import PANDA_JOINTS  # noqa: E402
from workcell.ros.conversions import make_header  # noqa: E402
from workcell.ros.joint_states import JointStateHistory  # noqa: E402

MS = 1_000_000
VALUE = {n: 0.1 * (k + 1) for k, n in enumerate(PANDA_JOINTS)}
ARM, FINGERS = PANDA_JOINTS[:7], PANDA_JOINTS[7:]


def js(stamp_ns: int, names=PANDA_JOINTS, offset: float = 0.0) -> JointState:
    return JointState(header=make_header("", stamp_ns), name=list(names),
                      position=[VALUE[n] + offset for n in names])


def test_the_window_holds_the_messages_within_the_tolerance_nearest_first_whatever_their_arrival_order():
    h = JointStateHistory()
    for t in (30, 10, 20, 50, 0):  # out of order, as from two publishers
        h.add_message(js(t * MS, offset=t))
    w = h.window(22 * MS, 9 * MS)
    assert [round(m.position[0] - VALUE[PANDA_JOINTS[0]]) for m in w.messages] == [20, 30]
    assert w.nearest_offset_ns == -2 * MS
    robot = w.robot_state(np.eye(4))
    np.testing.assert_allclose(robot.joint_positions, [VALUE[n] + 20 for n in PANDA_JOINTS])
    far = h.window(200 * MS, 9 * MS)
    assert far.messages == [] and far.nearest_offset_ns == -150 * MS
    assert far.robot_state(np.eye(4)) is None and "-150 ms from the frame" in far.problem("/joint_states")


def test_an_arm_and_a_gripper_published_apart_are_merged_each_joint_from_its_nearest_message():
    h = JointStateHistory()
    h.add_message(js(100 * MS, ARM, offset=1.0))
    h.add_message(js(104 * MS, FINGERS, offset=2.0))
    h.add_message(js(180 * MS, PANDA_JOINTS, offset=3.0))  # all joints, but outside the tolerance
    robot = h.window(101 * MS, 20 * MS).robot_state(np.eye(4))
    np.testing.assert_allclose(robot.joint_positions[:7], [VALUE[n] + 1.0 for n in ARM])
    np.testing.assert_allclose(robot.joint_positions[7:], [VALUE[n] + 2.0 for n in FINGERS])
    only_arm = JointStateHistory()
    only_arm.add_message(js(100 * MS, ARM))
    w = only_arm.window(100 * MS, 20 * MS)
    assert w.robot_state(np.eye(4)) is None
    assert "lack panda_finger_joint1, panda_finger_joint2" in w.problem("/joint_states")


def test_a_message_whose_positions_do_not_match_its_names_is_skipped_and_the_next_nearest_used():
    h = JointStateHistory()
    bad = js(100 * MS)
    bad.position = bad.position[:-1]
    h.add_message(bad)
    h.add_message(js(110 * MS, offset=5.0))
    robot = h.window(100 * MS, 20 * MS).robot_state(np.eye(4))
    np.testing.assert_allclose(robot.joint_positions, [VALUE[n] + 5.0 for n in PANDA_JOINTS])


def test_maxlen_keeps_the_newest_and_an_empty_history_says_so():
    h = JointStateHistory(maxlen=3)
    assert h.window(0, MS).problem("/joint_states") == "no joint state on /joint_states yet"
    for t in range(5):
        h.add_message(js(t * MS))
    assert len(h) == 3 and h.stamps == [2 * MS, 3 * MS, 4 * MS]


def test_stored_items_are_decoded_when_asked_for():
    from rclpy.serialization import deserialize_message, serialize_message

    h = JointStateHistory(decode=lambda data: deserialize_message(data, JointState))
    h.add(5 * MS, serialize_message(js(5 * MS)))
    robot = h.window(5 * MS, 0).robot_state(np.eye(4))
    np.testing.assert_allclose(robot.joint_positions, [VALUE[n] for n in PANDA_JOINTS])
