"""workcell.ros.tf_buffer: composing the frame tree, lookups at a time, TF messages."""

from __future__ import annotations

import numpy as np
import pytest

from workcell.geometry import quaternion_from_yaw
from workcell.records import Pose
from workcell.ros import conversions as cv
from workcell.ros.tf_buffer import TfBuffer, TransformError

# --- TF buffer ----------------------------------------------------------------------------


def _T(xyz, yaw=0.0) -> np.ndarray:  # noqa: ANN001
    return Pose(np.asarray(xyz, float), quaternion_from_yaw(yaw)).matrix()


def test_tf_buffer_composes_the_tree() -> None:
    buf = TfBuffer()
    T_w_base = _T([0.5, 0, 0], 0.3)
    T_w_link = _T([0.2, 0.1, 0.8], 1.0)
    T_link_opt = _T([0.0, 0.015, 0.0], -0.5)
    buf.set_transform(T_w_base, "world", "panda_link0", 0, static=True)
    buf.set_transform(T_w_link, "world", "camera_link", 0, static=True)
    buf.set_transform(T_link_opt, "/camera_link", "camera_color_optical_frame", 0, static=True)
    np.testing.assert_allclose(buf.lookup("world", "camera_color_optical_frame"), T_w_link @ T_link_opt, atol=1e-12)
    np.testing.assert_allclose(buf.lookup("camera_color_optical_frame", "world"),
                               np.linalg.inv(T_w_link @ T_link_opt), atol=1e-12)
    # across branches: base <- optical = inv(T_w_base) @ T_w_link @ T_link_opt
    np.testing.assert_allclose(buf.lookup("panda_link0", "camera_color_optical_frame"),
                               np.linalg.inv(T_w_base) @ T_w_link @ T_link_opt, atol=1e-12)
    np.testing.assert_array_equal(buf.lookup("world", "world"), np.eye(4))
    with pytest.raises(TransformError, match="unknown"):
        buf.lookup("world", "nowhere")
    buf.set_transform(np.eye(4), "map", "odom", 0)
    with pytest.raises(TransformError, match="not connected"):
        buf.lookup("world", "odom")


def test_tf_buffer_times_and_messages() -> None:
    from tf2_msgs.msg import TFMessage

    buf = TfBuffer(cache_s=1.0)
    buf.set_transform(_T([0, 0, 1]), "world", "camera_link", 0, static=True)
    for k in range(5):  # object moves 1 cm per 100 ms
        buf.set_transform(_T([0.01 * k, 0, 0]), "camera_link", "object_a", k * 100_000_000)
    assert buf.lookup("world", "object_a")[0, 3] == pytest.approx(0.04)  # latest
    assert buf.lookup("world", "object_a", 210_000_000)[0, 3] == pytest.approx(0.02)  # nearest
    with pytest.raises(TransformError, match="within 10 ms"):
        buf.lookup("world", "object_a", 250_000_000, tolerance_ns=10_000_000)
    assert not buf.can_transform("world", "object_a", 5_000_000_000)
    buf.set_transform(_T([1, 0, 0]), "camera_link", "object_a", 3_000_000_000)  # old ones leave the cache
    assert not buf.can_transform("world", "object_a", 0, tolerance_ns=1)

    msg = TFMessage(transforms=[cv.matrix_to_transform_stamped(_T([0, 0, 0.5]), "world", "panda_link0", 9)])
    bad = cv.matrix_to_transform_stamped(np.eye(4), "world", "bad", 9)
    bad.transform.rotation.w = 0.0
    msg.transforms.append(bad)
    with pytest.raises(TransformError, match="1 invalid"):
        buf.add_message(msg, static=True)
    assert buf.lookup("world", "panda_link0")[2, 3] == pytest.approx(0.5)  # the valid one was stored


# --- TfListener over real DDS, publisher in another process -------------------------------

_TF_PUBLISHER = r"""
import sys, time
import numpy as np
import rclpy
from tf2_msgs.msg import TFMessage
from workcell.geometry import quaternion_from_yaw
from workcell.records import Pose
from workcell.ros import conversions as cv
from workcell.ros.qos import latched_qos, reliable_qos

rclpy.init()
node = rclpy.create_node("tf_test_publisher")
static = node.create_publisher(TFMessage, "/tf_static", latched_qos(100))  # as tf2_ros StaticTransformBroadcaster
moving = node.create_publisher(TFMessage, "/tf", reliable_qos(100))        # as tf2_ros TransformBroadcaster
T_w_link = Pose(np.array([0.4, 0.0, 0.6]), quaternion_from_yaw(0.5)).matrix()
T_link_opt = Pose(np.array([0.0, 0.015, 0.0]), np.array([-0.5, 0.5, -0.5, 0.5])).matrix()
now = node.get_clock().now().nanoseconds
static.publish(TFMessage(transforms=[
    cv.matrix_to_transform_stamped(T_w_link, "world", "camera_link", now),
    cv.matrix_to_transform_stamped(T_link_opt, "camera_link", "camera_color_optical_frame", now),
]))
print("static published", flush=True)
k = 0
try:
    while rclpy.ok():
        T = Pose(np.array([0.01 * k, 0.0, 0.05]), quaternion_from_yaw(0.0)).matrix()
        moving.publish(TFMessage(transforms=[cv.matrix_to_transform_stamped(
            T, "world", "object_a", node.get_clock().now().nanoseconds)]))
        k += 1
        rclpy.spin_once(node, timeout_sec=0.05)
except KeyboardInterrupt:
    pass
"""


@pytest.mark.ros
def test_tf_listener_gets_static_as_late_joiner_and_dynamic_from_another_process() -> None:
    import signal
    import subprocess
    import sys
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from workcell.env import apply_ros_environment, ros_environment
    from workcell.ros.tf_buffer import TfListener

    proc = subprocess.Popen([sys.executable, "-c", _TF_PUBLISHER], env=ros_environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "static published"  # before our listener exists
        apply_ros_environment()
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = rclpy.create_node("tf_test_listener", context=context)
            buf = TfBuffer()
            TfListener(node, buf)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not (
                buf.can_transform("world", "camera_color_optical_frame") and buf.can_transform("world", "object_a")
            ):
                executor.spin_once(timeout_sec=0.1)
            T = buf.lookup("world", "camera_color_optical_frame")
            first_x = buf.lookup("world", "object_a")[0, 3]
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            later_x = buf.lookup("world", "object_a")[0, 3]
            executor.shutdown()
            node.destroy_node()
        finally:
            rclpy.shutdown(context=context)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    T_w_link = _T([0.4, 0.0, 0.6], 0.5)
    T_link_opt = Pose(np.array([0.0, 0.015, 0.0]), np.array([-0.5, 0.5, -0.5, 0.5])).matrix()
    np.testing.assert_allclose(T, T_w_link @ T_link_opt, atol=1e-9)
    # optical z (viewing direction) is the link's x axis: [1, 0, 0] rotated by yaw 0.5
    np.testing.assert_allclose(T[:3, 2], [np.cos(0.5), np.sin(0.5), 0.0], atol=1e-9)
    assert later_x > first_x  # /tf keeps streaming the moving object
