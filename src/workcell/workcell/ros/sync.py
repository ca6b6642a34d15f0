"""Pair messages of several topics by header stamp (message_filters is not in the wheels).

``StampSynchronizer`` is rclpy-free: feed it ``add(index, stamp_ns, msg)`` from each topic's
callback; when every input has a message whose stamp is within ``slop_ns`` of the others
(0 = exactly equal, as colour and aligned depth are), ``on_match(*msgs)`` is called with one
message per input, in input order, and everything older is dropped. Unpaired messages are
evicted once more than ``queue_size`` are waiting on an input, and counted in ``dropped``
(report them with NodeStats.drop).

``subscribe_synchronized(node, specs, callback)`` is the node-side helper:

    self.sync = subscribe_synchronized(
        self,
        [(Image, TOPIC_COLOR_IMAGE, sensor_qos()), (Image, TOPIC_DEPTH_IMAGE, sensor_qos()),
         (CameraInfo, TOPIC_RGBD_INFO, sensor_qos())],
        self.on_rgbd,            # on_rgbd(color, depth, info)
        queue_size=10,
    )
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any


def _stamp_ns_of(msg: Any) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


@dataclass
class StampSynchronizer:
    """n_inputs: number of topics. on_match: called with one message per input.
    queue_size: messages kept per input while waiting. slop_ns: largest stamp spread of a match."""

    n_inputs: int
    on_match: Callable[..., None]
    queue_size: int = 10
    slop_ns: int = 0
    matched: int = 0
    dropped: int = 0
    _queues: list[list[tuple[int, Any]]] = field(default_factory=list, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self) -> None:
        if self.n_inputs < 1 or self.queue_size < 1 or self.slop_ns < 0:
            raise ValueError(f"bad synchronizer settings: n_inputs={self.n_inputs}, queue_size={self.queue_size}, slop_ns={self.slop_ns}")
        self._queues = [[] for _ in range(self.n_inputs)]

    def add(self, index: int, stamp_ns: int, msg: Any) -> bool:
        """Add a message of input ``index``; returns True if it completed a match."""
        if not 0 <= index < self.n_inputs:
            raise IndexError(f"input {index} of {self.n_inputs}")
        with self._lock:
            q = self._queues[index]
            q.append((int(stamp_ns), msg))
            q.sort(key=lambda e: e[0])
            while len(q) > self.queue_size:
                q.pop(0)
                self.dropped += 1
            match = self._find_match()
        if match is None:
            return False
        self.on_match(*match)
        return True

    def add_msg(self, index: int, msg: Any) -> bool:
        """``add`` with the stamp taken from ``msg.header.stamp``."""
        return self.add(index, _stamp_ns_of(msg), msg)

    def _find_match(self) -> list[Any] | None:
        if any(not q for q in self._queues):
            return None
        # try the candidate stamps of input 0 from the newest: the newest complete set wins
        for t0, _ in reversed(self._queues[0]):
            picks = []
            for q in self._queues:
                best = min(q, key=lambda e: abs(e[0] - t0))
                if abs(best[0] - t0) > self.slop_ns:
                    break
                picks.append(best)
            else:
                stamps = [p[0] for p in picks]
                if max(stamps) - min(stamps) > self.slop_ns:
                    continue
                newest = max(stamps)
                for q in self._queues:  # drop everything at or before the match
                    n_before = len(q)
                    q[:] = [e for e in q if e[0] > newest]
                    self.dropped += n_before - len(q) - 1
                self.matched += 1
                return [p[1] for p in picks]
        return None

    def pending(self) -> list[int]:
        """Messages waiting per input."""
        with self._lock:
            return [len(q) for q in self._queues]


def subscribe_synchronized(
    node: Any,
    specs: Sequence[tuple[type, str, Any]],
    callback: Callable[..., None],
    queue_size: int = 10,
    slop_ns: int = 0,
) -> StampSynchronizer:
    """Create one subscription per (msg_type, topic, qos) on ``node`` feeding a StampSynchronizer."""
    sync = StampSynchronizer(len(specs), callback, queue_size=queue_size, slop_ns=slop_ns)
    subs = []
    for i, (msg_type, topic, qos) in enumerate(specs):
        subs.append(node.create_subscription(msg_type, topic, lambda m, i=i: sync.add_msg(i, m), qos))
    sync.subscriptions = subs  # type: ignore[attr-defined]  # keep them referenced
    return sync
