"""End to end: two probe nodes in two processes through `workcell launch`, over real DDS.

The talker publishes a 640x480 rgb8 image and a vision_msgs/Detection3DArray; the listener
checks every field (pixels byte for byte) against what the talker must have sent and
writes a JSON summary. The test also subscribes itself (a third process) and checks one
image and one detection array independently. Then SIGINT to `workcell launch` must end it
with exit code 0 and leave no node process behind.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from workcell.tools.probe_nodes import ProbeConfig, _differing_fields, expected_messages, missed_between
from workcell.tools.probe_pattern import probe_image

REPO = Path(__file__).resolve().parents[1]
PROBE_LAUNCH = REPO / "ros_ws" / "launch" / "probe.launch.yaml"


def test_probe_pattern_differs_per_pixel_and_frame() -> None:
    a, b = probe_image(1_000_000_000), probe_image(1_001_000_000)  # 1 ms apart
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8
    assert not np.array_equal(a, b)
    assert len({row.tobytes() for row in a}) == 480  # no two rows equal: a row shift shows
    assert len({a[:, u].tobytes() for u in range(640)}) == 640  # nor two columns


def test_listener_check_catches_a_changed_byte_and_a_wrong_stamp() -> None:
    cfg = ProbeConfig()
    img, dets = expected_messages(5_000_000_000, cfg)
    same_img, same_dets = expected_messages(5_000_000_000, cfg)
    assert _differing_fields(img, same_img) == [] and _differing_fields(dets, same_dets) == []
    data = bytearray(memoryview(same_img.data).tobytes())
    data[123_456] ^= 0x01
    same_img.data = bytes(data)
    assert _differing_fields(same_img, img) == ["data (1 of 921600 bytes)"]
    later_img, later_dets = expected_messages(5_007_000_000, cfg)
    later_img.header.stamp = img.header.stamp
    later_dets.header = dets.header
    assert _differing_fields(later_img, img) and _differing_fields(later_dets, dets)


def test_missed_messages_are_counted_from_stamp_gaps() -> None:
    ms = 1_000_000
    assert missed_between([]) == 0 and missed_between([5]) == 0
    assert missed_between([0, 100 * ms, 201 * ms, 299 * ms]) == 0  # jitter is not a loss
    assert missed_between([0, 100 * ms, 400 * ms, 500 * ms, 700 * ms]) == 3
    assert missed_between([300 * ms, 0, 100 * ms, 100 * ms]) == 1  # order and duplicates do not matter


def _receive_one_of_each(timeout_s: float) -> dict[str, object]:
    """Subscribe from this process (own rclpy context) and return one image and one detection array."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Detection3DArray

    from workcell.env import apply_ros_environment
    from workcell.ros.qos import sensor_qos

    apply_ros_environment()
    got: dict[str, object] = {}
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("probe_test_subscriber", context=context)
        node.create_subscription(Image, "/probe/image", lambda m: got.setdefault("image", m), sensor_qos())
        node.create_subscription(Detection3DArray, "/probe/detections", lambda m: got.setdefault("dets", m),
                                 sensor_qos())
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout_s
        while len(got) < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return got


@pytest.mark.ros
def test_probe_launch_delivers_image_and_detections_intact(tmp_path: Path) -> None:
    from workcell.launch.session import LaunchSession, pid_alive
    from workcell.ros.conversions import stamp_to_ns

    result = tmp_path / "probe.json"

    def summary() -> dict:
        try:
            return json.loads(result.read_text())
        except (OSError, ValueError):
            return {}

    with LaunchSession(PROBE_LAUNCH, {"result_path": str(result), "rate_hz": "10.0", "expect_count": "5"}) as s:
        s.wait_for(lambda: summary().get("done", False), timeout=90)
        pids = s.child_pids()
        assert set(pids) == {"probe_talker", "probe_listener"}, s.tail()
        assert len(set(pids.values())) == 2  # two processes
        assert summary()["pid"] == pids["probe_listener"]

        got = _receive_one_of_each(timeout_s=30)
        assert set(got) == {"image", "dets"}, s.tail()
        cfg = ProbeConfig()
        for key, index in (("image", 0), ("dets", 1)):
            msg = got[key]
            want = expected_messages(stamp_to_ns(msg.header.stamp), cfg)[index]
            assert _differing_fields(msg, want) == [], key
        img = got["image"]
        assert (img.width, img.height, img.encoding, img.step) == (640, 480, "rgb8", 640 * 3)
        assert len(got["dets"].detections) == 3

        rc = s.stop()
        out = s.output
        # checked before leaving the block: LaunchSession.close() would SIGKILL leftovers
        deadline = time.monotonic() + 5
        while any(pid_alive(p) for p in pids.values()) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [label for label, p in pids.items() if pid_alive(p)]
    assert rc == 0, out
    assert not left, f"still running after SIGINT: {left}\n{out}"
    for label in ("probe_talker", "probe_listener"):
        assert f"[{label}] " in out  # logs streamed with the node name
    final = summary()
    for kind in ("image", "detections"):
        assert final[kind]["intact"] >= 5, final
        assert final[kind]["corrupt"] == 0, final
    assert (final["width"], final["height"]) == (640, 480)
    assert "Traceback" not in out, out
