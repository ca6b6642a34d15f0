"""workcell.ros.latest_frame.LatestFrameWorker: the perception nodes' worker keeps only the newest frame,
counts the frames it replaced as drops, reports bad frames and failures, and keeps running."""

from __future__ import annotations

import threading
import time

from workcell.errors import InputError
from workcell.ros.diagnostics import NodeStats
from workcell.ros.latest_frame import LatestFrameWorker


class ListLogger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def warning(self, message: str) -> None:
        self.lines.append(("warning", message))

    def error(self, message: str) -> None:
        self.lines.append(("error", message))


def wait_until(pred, timeout_s: float = 10.0) -> bool:  # noqa: ANN001
    deadline = time.monotonic() + timeout_s
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.005)
    return pred()


def test_frames_arriving_while_busy_replace_the_pending_one() -> None:
    started, release = threading.Event(), threading.Event()
    done: list[int] = []

    def process(frame: int) -> None:
        started.set()
        if frame == 0:
            assert release.wait(10.0)
        done.append(frame)

    stats = NodeStats(name="test")
    worker = LatestFrameWorker(process, stats, ListLogger(), name="test_worker")
    worker.start()
    try:
        assert worker.submit(0) is False
        assert started.wait(10.0)  # frame 0 is being processed: the worker is busy
        assert [worker.submit(k) for k in (1, 2, 3)] == [False, True, True]
        release.set()
        assert wait_until(lambda: len(done) == 2)
        time.sleep(0.05)
        assert done == [0, 3]  # 1 and 2 were replaced before the worker got to them
        assert stats.dropped == 2
        assert worker.submit(4) is False  # nothing pending any more
        assert wait_until(lambda: done[-1:] == [4])
    finally:
        worker.stop()
    assert not worker.running


def test_bad_frames_and_failures_are_reported_and_the_worker_keeps_running() -> None:
    done: list[str] = []

    def process(frame: str) -> None:
        if frame == "bad":
            raise InputError("depth is 8UC1, expected 16UC1")
        if frame == "crash":
            raise RuntimeError("out of memory")
        done.append(frame)

    stats, log = NodeStats(name="test"), ListLogger()
    worker = LatestFrameWorker(process, stats, log, what="APEX")
    worker.start()
    try:
        for k, frame in enumerate(("bad", "crash", "good")):
            worker.submit(frame)
            assert wait_until(lambda n=k + 1: len(log.lines) + len(done) >= n)  # one frame at a time
        assert done == ["good"]
        assert log.lines == [
            ("warning", "frame rejected: InputError: depth is 8UC1, expected 16UC1"),
            ("error", "APEX failed on a frame: RuntimeError: out of memory"),
        ]
        assert stats.rejected_by_reason == {"InputError": 1, "RuntimeError": 1}
        assert stats.dropped == 0
    finally:
        worker.stop()


def test_stop_discards_the_pending_frame_and_start_runs_again() -> None:
    release = threading.Event()
    done: list[int] = []

    def process(frame: int) -> None:
        release.wait(10.0)
        done.append(frame)

    worker = LatestFrameWorker(process, NodeStats(name="test"), ListLogger())
    worker.start()
    worker.start()  # already running: no second thread
    assert sum(t.name == "frame_worker" for t in threading.enumerate()) == 1
    worker.submit(0)
    assert wait_until(lambda: not worker._has_pending)  # taken by the worker
    worker.submit(1)
    threading.Timer(0.1, release.set).start()
    worker.stop()
    assert not worker.running and done == [0]  # the frame in progress finished, the pending one is gone
    worker.start()
    worker.submit(2)
    assert wait_until(lambda: done == [0, 2])
    worker.stop()
