"""/diagnostics from a real node in another process: counts, and bad input that is rejected.

The probe listener runs in its own process (started with `workcell run`); this test
process publishes a wrong-size image to it, then a correct one, and reads the listener's
DiagnosticArray: the bad frame is counted as rejected (level WARN, reason named), the
node keeps running and accepts the good frame afterwards.
"""

from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest

from workcell.env import apply_ros_environment, ros_environment
from workcell.launch.session import workcell_executable


@pytest.mark.ros
def test_listener_reports_rejected_input_on_diagnostics_and_keeps_running() -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from workcell.ros.diagnostics import status_values
    from workcell.ros.qos import reliable_qos, sensor_qos
    from workcell.tools.probe_nodes import ProbeConfig, expected_messages

    topic = "/diagtest/image"
    listener = subprocess.Popen(
        [workcell_executable(), "run", "workcell", "probe_listener", "--ros-args", "-r", "__node:=diag_listener",
         "-p", f"image_topic:={topic}", "-p", "detections_topic:=/diagtest/detections"],
        env=ros_environment(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    apply_ros_environment()
    context = rclpy.Context()
    rclpy.init(context=context)
    statuses: list = []
    try:
        node = rclpy.create_node("diag_test", context=context)
        pub = node.create_publisher(Image, topic, sensor_qos())

        def on_diag(msg: DiagnosticArray) -> None:
            statuses.extend(s for s in msg.status if s.name == "/diag_listener")

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, reliable_qos(10))
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(node)

        def spin_until(pred, timeout: float) -> bool:  # noqa: ANN001
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                ex.spin_once(timeout_sec=0.05)
                if pred():
                    return True
            return False

        assert spin_until(lambda: pub.get_subscription_count() > 0 and statuses, 30), "listener not up"
        from workcell.ros.conversions import numpy_to_image

        def values() -> dict:
            return status_values(statuses[-1]) if statuses else {}

        bad = numpy_to_image(np.zeros((10, 10, 3), np.uint8), "rgb8", time.time_ns(), "camera_color_optical_frame")
        assert spin_until(lambda: pub.publish(bad) or values().get("rejected", "0") != "0", 20), values()
        v = values()
        assert statuses[-1].level == bytes([1]), v  # WARN
        assert "10x10" in v.get("last rejection", ""), v
        assert listener.poll() is None  # still running
        good, _ = expected_messages(time.time_ns(), ProbeConfig())
        assert spin_until(lambda: pub.publish(good) or values().get("frames out", "0") != "0", 20), values()
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        if listener.poll() is None:
            listener.send_signal(signal.SIGINT)
        out = listener.communicate(timeout=20)[0]
    assert listener.returncode == 0, out
    assert "Traceback" not in out
