"""workcell.ros.sync: pairing colour, depth and camera_info by stamp (no DDS needed)."""

from __future__ import annotations

import pytest
from sensor_msgs.msg import CameraInfo, Image

from workcell.ros.conversions import ns_to_stamp
from workcell.ros.sync import StampSynchronizer


def _img(ns: int) -> Image:
    m = Image()
    m.header.stamp = ns_to_stamp(ns)
    return m


def test_exact_pairs_in_any_arrival_order_and_counts_drops() -> None:
    got: list[tuple] = []
    s = StampSynchronizer(3, lambda *m: got.append(m), queue_size=3)
    info = CameraInfo()
    info.header.stamp = ns_to_stamp(100)
    assert not s.add_msg(0, _img(100))
    assert not s.add_msg(1, _img(100))
    assert s.add_msg(2, info)
    assert len(got) == 1 and got[0][2] is info
    # depth of frame 200 is lost; frame 300 completes and 200's colour/info are dropped
    s.add_msg(0, _img(200))
    s.add_msg(2, _img(200))
    s.add_msg(1, _img(300))
    s.add_msg(0, _img(300))
    assert s.add_msg(2, _img(300))
    assert [m[0].header.stamp.nanosec for m in got] == [100, 300]
    assert s.dropped == 2 and s.matched == 2 and s.pending() == [0, 0, 0]


def test_queue_bound_and_slop() -> None:
    got: list[tuple] = []
    s = StampSynchronizer(2, lambda *m: got.append(m), queue_size=2)
    for t in (1, 2, 3):
        s.add(0, t, f"c{t}")
    assert s.pending() == [2, 0] and s.dropped == 1
    assert not s.add(1, 1, "d1")  # evicted already
    assert s.add(1, 3, "d3") and got[-1] == ("c3", "d3")
    loose = StampSynchronizer(2, lambda *m: got.append(m), slop_ns=5)
    loose.add(0, 100, "a")
    assert not loose.add(1, 110, "far")
    assert loose.add(1, 104, "near") and got[-1] == ("a", "near")
    with pytest.raises(ValueError):
        StampSynchronizer(0, print)
    with pytest.raises(IndexError):
        loose.add(5, 0, None)


def test_planner_camera_frames_pair_colour_and_depth_fed_from_parallel_threads() -> None:
    """The planner's CameraFrames on a real rclpy node, its colour and depth inputs fed from two
    threads at once, as a multi-threaded executor with a reentrant group does: nothing raises and
    every message is paired once, dropped or still waiting, never used twice (a hand-kept pairing
    once popped one pair twice in CI; not reproduced under this stress, so this guards the count)."""
    import threading

    import rclpy
    from rclpy.node import Node

    from rearrange_planner.ros_io import CameraFrames
    from workcell.env import apply_ros_environment

    apply_ros_environment()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("camera_frames_test", context=ctx)
    try:
        frames = CameraFrames(node)
        frames._on_info(CameraInfo())
        n = 2000
        errors: list[BaseException] = []
        start = threading.Barrier(2)

        def feed(index: int) -> None:
            try:
                start.wait()
                for t in range(1, n + 1):
                    frames.sync.add_msg(index, _img(t))
            except BaseException as exc:  # noqa: BLE001 (reported below)
                errors.append(exc)

        threads = [threading.Thread(target=feed, args=(i,)) for i in (0, 1)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert not errors, errors
        # every message was paired once, dropped (the other input ran a queue ahead) or still waits
        assert frames.count == frames.sync.matched > 0
        assert 2 * frames.sync.matched + frames.sync.dropped + sum(frames.sync.pending()) == 2 * n
        assert frames._latest is not None and n - frames.sync.queue_size <= frames._latest[0] <= n
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
