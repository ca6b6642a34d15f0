"""Input faults a perception node reports and survives (workcell.ros.faults, workcell.ros.managed).

The logic alone (steady-time stale watch, stamp jumps, the QoS advice), then the apex_tracker node in its own
process over real DDS: a silent camera is "stale input" on /diagnostics and publishing resumes with the next
frames; a stamp going back resets the tracks, logged once and counted; a reliable subscriber of its best-effort
detections gets one log line with the fix and a warning while it is there; a camera_info of another size is
counted as rejected while the tracks keep coming."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from workcell.ros.faults import StaleInputWatch, TimeJumpGuard, qos_fix

S = 1_000_000_000


def test_stale_watch_reports_a_gap_once_and_its_end() -> None:
    t = [0.0]
    w = StaleInputWatch(1.0, clock=lambda: t[0])
    t[0] = 5.0
    assert w.check() is None  # nothing arrived yet: not stale
    assert w.arrived() is None
    t[0] = 5.9
    assert w.check() is None
    t[0] = 6.2
    assert w.check() == pytest.approx(1.2) and w.stale
    t[0] = 7.0
    assert w.check() is None and w.stale  # reported once per gap
    t[0] = 8.0
    assert w.arrived() == pytest.approx(3.0) and not w.stale and w.gaps == 1


def test_time_jump_guard_on_stamps_and_clock_jumps() -> None:
    g = TimeJumpGuard(back_s=0.0, forward_s=1.0)
    assert g.check(10 * S) is None and g.check(10 * S + S // 10) is None
    assert g.check(9 * S) == "input stamp went back 1.100 s"
    assert g.check(9 * S + S // 2) is None
    assert g.check(12 * S) == "input stamp jumped forward 2.500 s"
    assert g.clock_jumped(-30 * S) and g.check(12 * S + S // 10) == "ROS clock jumped -30.000 s"
    assert g.count == 3
    g.forget()
    assert not g.clock_jumped(-5 * S)  # nothing seen since the reset: nothing to carry over
    assert g.check(1 * S) is None
    tolerant = TimeJumpGuard(back_s=0.5)
    assert tolerant.check(10 * S) is None and tolerant.check(10 * S - S // 5) is None and tolerant.check(5 * S)


def test_qos_advice_names_the_topic_and_the_fix() -> None:
    text = qos_fix("publisher", "/apex/detections", "RELIABILITY", "best_effort volatile keep_last(5)")
    assert "/apex/detections" in text and "subscribe best effort" in text
    text = qos_fix(
        "subscription", "/camera/x", "RELIABILITY", "reliable volatile keep_last(5)", "set input_reliable:=false"
    )
    assert "publish /camera/x reliable" in text and "input_reliable:=false" in text


def test_node_stats_warnings_and_lifecycle_state_in_the_status() -> None:
    from workcell.ros import diagnostics as dg

    t = [0.0]
    stats = dg.NodeStats(name="/n", clock=lambda: t[0])
    stats.set_state("inactive")
    stats.rejected("no camera_info yet")
    assert stats.level() == (dg.OK, "inactive")  # problems of the active period are not the state's
    assert dg.status_values(stats.to_status())["lifecycle state"] == "inactive"
    stats.set_state("active")
    assert stats.level()[0] == dg.WARN and "last rejection: no camera_info yet" in stats.level()[1]
    stats.set_warning("stale", "stale input: no frame for 1.2 s")
    stats.set_warning("jump", "time jump: input stamp went back 3.000 s", hold_s=5.0)
    assert stats.level() == (dg.WARN, "stale input: no frame for 1.2 s; time jump: input stamp went back 3.000 s")
    t[0] = 6.0
    stats.set_warning("stale", None)
    assert stats.warnings() == [] and stats.level() == (dg.OK, "waiting for input")
    stats.set_error("configure failed: no checkpoint")
    assert stats.level() == (dg.ERROR, "configure failed: no checkpoint")


def frames(n: int = 6, size: int = 128) -> list[np.ndarray]:
    """Coloured squares moving over a grey table, (size, size, 3) uint8."""
    out = []
    for k in range(n):
        img = np.full((size, size, 3), 110, np.uint8)
        img[30:60, 20 + 3 * k : 50 + 3 * k] = (200, 40, 40)
        img[70:100, 70:100] = (40, 60, 200)
        out.append(img)
    return out


@pytest.mark.ros
def test_apex_node_stale_input_time_jump_qos_mismatch_and_camera_info_size(tmp_path: Path) -> None:
    from faults_support import CONFIG, Probe, is_stale, wait_until, workcell_run
    from sensor_msgs.msg import CameraInfo, Image
    from vision_msgs.msg import Detection2DArray

    from workcell import constants as C
    from workcell.records import CameraModel
    from workcell.ros.conversions import camera_model_to_info, numpy_to_image
    from workcell.ros.qos import reliable_qos, sensor_qos

    ckpt = Path(__file__).resolve().parents[1] / "models" / "apex_cpu" / "model.pt"
    if not ckpt.exists():
        pytest.skip(f"{ckpt} is not shipped")
    probe = Probe("apex_fault_probe")
    apex = workcell_run(
        "apex_tracker", "apex_tracker", {"checkpoint": str(ckpt)}, tmp_path / "apex.log", CONFIG / "apex.yaml"
    )
    imgs = frames()
    stamp = [1_000 * S]
    try:
        probe.watch(C.TOPIC_APEX_DETECTIONS, Detection2DArray)
        pub = probe.node.create_publisher(Image, C.TOPIC_COLOR_IMAGE, sensor_qos())
        pub_info = probe.node.create_publisher(CameraInfo, C.TOPIC_COLOR_INFO, sensor_qos())

        def send(k: int = 0) -> None:
            pub.publish(numpy_to_image(imgs[k % len(imgs)], "rgb8", stamp[0], C.FRAME_CAMERA_OPTICAL))
            stamp[0] += S // 10

        def feed(pred, timeout: float, what: str) -> float:  # noqa: ANN001
            deadline = time.monotonic() + timeout
            k = 0
            while not pred():
                if time.monotonic() > deadline or not apex.alive():
                    wait_until(pred, 0, what, apex)
                send(k)
                k += 1
                time.sleep(0.2)
            return time.monotonic()

        def statuses(after: float) -> list:
            return probe.statuses("apex_tracker", after)

        wait_until(lambda: pub.get_subscription_count() > 0, 120, "apex_tracker subscribes", apex)
        t = time.monotonic()
        feed(lambda: probe.count(C.TOPIC_APEX_DETECTIONS, t) >= 3, 120, "tracks published")

        # the camera goes silent: stale input on /diagnostics; frames again: tracks again, the warning goes
        t_silent = time.monotonic()
        wait_until(lambda: any(is_stale(s) for s in statuses(t_silent)), 30, "stale input reported", apex)
        first = next(s for s in statuses(t_silent) if is_stale(s))
        print(f"stale input reported {first[0] - t_silent:.2f} s after the last frame: {first[3]!r}")
        assert first[3].startswith("stale input") and apex.alive()
        assert not any(is_stale(s) for s in statuses(0.0) if s[0] < t_silent)
        t = time.monotonic()
        feed(lambda: probe.count(C.TOPIC_APEX_DETECTIONS, t) > 0, 60, "tracks published after the gap")
        t_back = time.monotonic()
        feed(lambda: any(not is_stale(s) for s in statuses(t_back)), 30, "stale warning cleared")
        wait_until(lambda: "input resumed after" in apex.text(), 10, "recovery logged", apex)

        # a stamp 30 s back (a looped bag): the tracks are reset, said once
        stamp[0] -= 30 * S
        t = time.monotonic()
        feed(lambda: any(int(s[4].get("resets on time jumps", 0)) >= 1 for s in statuses(t)), 60, "jump reported")
        jump = next(s for s in statuses(t) if int(s[4].get("resets on time jumps", 0)) >= 1)
        assert "went back 29.900 s" in jump[4].get("last time jump", ""), jump  # 30 s back from the next stamp
        assert apex.text().count("time jump (input stamp went back") == 1

        # a reliable subscriber of the best-effort detections: logged once with the fix, a warning while it is there
        reliable = probe.node.create_subscription(
            Detection2DArray, C.TOPIC_APEX_DETECTIONS, lambda m: None, reliable_qos(5)
        )
        t = time.monotonic()
        feed(lambda: any("incompatible QoS" in s[3] for s in statuses(t)), 30, "QoS mismatch reported")
        assert "subscribe best effort" in next(s for s in statuses(t) if "incompatible QoS" in s[3])[3]
        wait_until(lambda: "incompatible QoS" in apex.text(), 10, "QoS mismatch logged", apex)
        probe.node.destroy_subscription(reliable)
        t = time.monotonic()
        feed(lambda: any("incompatible QoS" not in s[3] for s in statuses(t + 1.5)), 30, "QoS warning cleared")
        assert apex.text().count("incompatible QoS: a subscriber of") == 1

        # a camera_info of another size than the images: rejected and counted, the tracks keep coming
        cam = CameraModel(640, 480, np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]))
        pub_info.publish(camera_model_to_info(cam, stamp[0]))
        t = time.monotonic()

        def info_rejected() -> bool:
            return any("CameraInfoError" in s[4].get("last rejection", "") for s in statuses(t))

        feed(lambda: info_rejected() and probe.count(C.TOPIC_APEX_DETECTIONS, t) > 0, 60, "camera_info size rejected")
        assert "camera_info is 640x480 but the image is 128x128" in apex.text() and apex.alive()
    finally:
        apex.stop()
        probe.close()


@pytest.mark.ros
def test_a_jump_of_the_ros_clock_resets_at_the_next_frame() -> None:
    """rclpy's clock-jump callback on a use_sim_time node: /clock set back, then sim time switched off."""
    import rclpy
    from builtin_interfaces.msg import Time
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from workcell.env import apply_ros_environment
    from workcell.ros.managed import ManagedPerceptionNode

    class Node(ManagedPerceptionNode):
        def _configure(self) -> None:
            pass

        def _activate(self) -> None:
            pass

    apply_ros_environment()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    node = Node(
        "clock_jump_probe", hardware_id="test", context=ctx, cli_args=["--ros-args", "-p", "use_sim_time:=true"]
    )
    other = rclpy.create_node("clock_jump_clock", context=ctx)
    try:
        node.start()
        assert node.lifecycle_state() == "active"
        pub = other.create_publisher(Clock, "/clock", 10)
        ex.add_node(node)
        ex.add_node(other)

        def clock(sec: int) -> None:
            pub.publish(Clock(clock=Time(sec=sec)))
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline and node.get_clock().now().nanoseconds != sec * S:
                ex.spin_once(timeout_sec=0.05)
            assert node.get_clock().now().nanoseconds == sec * S

        clock(100)
        assert node.take_time_jump(100 * S) is None
        clock(40)
        assert node.take_time_jump(40 * S) == "ROS clock jumped -60.000 s"  # once: the stamp itself is not a jump
        assert node.take_time_jump(40 * S + 1) is None
        node.set_parameters([Parameter("use_sim_time", value=False)])
        assert node.take_time_jump(41 * S) == "ROS time switched off (use_sim_time)"
        assert node.time_jumps.count == 2 and node.stats.summary()["extra"]["resets on time jumps"] == 2
    finally:
        ex.shutdown()
        node.destroy_node()
        other.destroy_node()
        rclpy.shutdown(context=ctx)


def test_a_publish_on_a_shut_down_context_is_the_process_ending_not_a_fault() -> None:
    """A goal's feedback or a frame's outputs published while Ctrl-C shuts the context down: dropped quietly;
    any other error of a publish still raises."""
    from workcell.ros.runner import context_is_down, publish_feedback

    class Handle:
        def __init__(self, error: Exception | None) -> None:
            self.error, self.sent = error, []

        def publish_feedback(self, fb: object) -> None:
            if self.error is not None:
                raise self.error
            self.sent.append(fb)

    ok = Handle(None)
    assert publish_feedback(ok, "fb") and ok.sent == ["fb"]
    down = RuntimeError("Failed to publish: publisher's context is invalid, at /project/src/rcl/publisher.c:423")
    assert context_is_down(down) and not publish_feedback(Handle(down), "fb")
    with pytest.raises(RuntimeError, match="message too large"):
        publish_feedback(Handle(RuntimeError("message too large")), "fb")
    assert not context_is_down(ValueError("publisher's context is invalid"))
