"""Per-node health counters published on /diagnostics.

``NodeStats`` counts frames in/out, dropped frames, rejected inputs by reason, latency and
output rate, and holds named warnings (stale input, incompatible QoS, a time jump) and the
lifecycle state of a managed node. It needs no rclpy (only the diagnostic_msgs message
types), so it is unit tested on its own; a node attaches it with
``attach_diagnostics(node, stats)``, which publishes one diagnostic_msgs/DiagnosticArray
per second of steady time (and at once on ``publish()``).

Typical node code::

    self.stats = NodeStats(name=self.get_name(), hardware_id="dreamup3d")
    attach_diagnostics(self, self.stats)
    ...
    self.stats.frame_in()
    try:
        frame = rgbd_from_msgs(color, depth, info)
    except InputError as exc:
        self.stats.rejected(exc)          # counted by reason, logged by the caller
        return
    ...
    self.stats.frame_out(latency_s=time.monotonic() - t0)
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from workcell.constants import TOPIC_DIAGNOSTICS

# DiagnosticStatus levels as ints (the message constants are bytes)
OK = ord(DiagnosticStatus.OK)
WARN = ord(DiagnosticStatus.WARN)
ERROR = ord(DiagnosticStatus.ERROR)
STALE = ord(DiagnosticStatus.STALE)


def _reason_of(reason: BaseException | str) -> str:
    if isinstance(reason, BaseException):
        return type(reason).__name__ + (f": {reason}" if str(reason) else "")
    return str(reason)


@dataclass
class NodeStats:
    """Thread-safe counters of one node.

    name: status name (the node's fully qualified name). hardware_id: component name.
    window_s: time window of the output rate and of "recent" rejections/drops.
    latency_window: number of most recent latencies kept for the statistics.
    clock: monotonic time source in seconds (injectable for tests).
    """

    name: str
    hardware_id: str = ""
    window_s: float = 5.0
    latency_window: int = 500
    clock: Callable[[], float] = time.monotonic
    frames_in: int = 0
    frames_out: int = 0
    dropped: int = 0
    rejected_by_reason: Counter = field(default_factory=Counter)
    _latencies: deque = field(default_factory=deque, repr=False)
    _out_times: deque = field(default_factory=deque, repr=False)
    _recent_problems: deque = field(default_factory=deque, repr=False)
    _error: str = ""
    _state: str = ""
    _warnings: dict = field(default_factory=dict, repr=False)
    _extra: dict = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    # --- counting -------------------------------------------------------------------------
    def frame_in(self, n: int = 1) -> None:
        with self._lock:
            self.frames_in += n

    def frame_out(self, latency_s: float | None = None) -> None:
        """One output published; ``latency_s`` = input stamp (or receipt) to publish."""
        now = self.clock()
        with self._lock:
            self.frames_out += 1
            self._out_times.append(now)
            if latency_s is not None:
                self._latencies.append(float(latency_s))
                while len(self._latencies) > self.latency_window:
                    self._latencies.popleft()
            self._trim(now)

    def drop(self, n: int = 1) -> None:
        """Frames skipped (queue full, node busy)."""
        now = self.clock()
        with self._lock:
            self.dropped += n
            self._recent_problems.append(now)

    def rejected(self, reason: BaseException | str) -> str:
        """An input refused (bad encoding, mismatched sizes, ...); returns the reason text."""
        text = _reason_of(reason)
        key = text.split(":", 1)[0] if isinstance(reason, BaseException) else text
        now = self.clock()
        with self._lock:
            self.rejected_by_reason[key] += 1
            self._recent_problems.append(now)
            self._extra["last rejection"] = text
        return text

    def set_error(self, message: str) -> None:
        """Mark the node as failing (e.g. model not loaded); '' clears it."""
        with self._lock:
            self._error = message

    def set_warning(self, key: str, message: str | None, hold_s: float | None = None) -> None:
        """A named condition that makes the status WARN (e.g. "stale": "stale input: ..."), with ``message``
        as the status message; None or '' clears it. ``hold_s``: the warning clears itself after that long."""
        until = None if hold_s is None else self.clock() + float(hold_s)
        with self._lock:
            if message:
                self._warnings[key] = (str(message), until)
            else:
                self._warnings.pop(key, None)

    def warnings(self) -> list[str]:
        """The messages of the warnings in force, in the order they were set."""
        now = self.clock()
        with self._lock:
            for key in [k for k, (_, until) in self._warnings.items() if until is not None and now > until]:
                del self._warnings[key]
            return [m for m, _ in self._warnings.values()]

    def set_state(self, state: str) -> None:
        """The node's lifecycle state (unconfigured, inactive, active, finalized); '' for a plain node."""
        with self._lock:
            self._state = state

    def set_value(self, key: str, value: object) -> None:
        """An extra key/value shown in the status (e.g. the pipeline name)."""
        with self._lock:
            self._extra[key] = value

    # --- reading ----------------------------------------------------------------------------
    def _trim(self, now: float) -> None:
        for q in (self._out_times, self._recent_problems):
            while q and now - q[0] > self.window_s:
                q.popleft()

    def rate_hz(self) -> float:
        """Outputs per second over the last ``window_s``."""
        now = self.clock()
        with self._lock:
            self._trim(now)
            n = len(self._out_times)
            if n < 2:
                return 0.0
            span = self._out_times[-1] - self._out_times[0]
            return (n - 1) / span if span > 0 else 0.0

    def latency(self) -> dict[str, float]:
        """mean / p50 / p95 / max of the recent latencies in seconds (NaN if none)."""
        with self._lock:
            lat = np.array(self._latencies, dtype=float)
        if lat.size == 0:
            return {"mean": float("nan"), "p50": float("nan"), "p95": float("nan"), "max": float("nan")}
        return {
            "mean": float(lat.mean()),
            "p50": float(np.percentile(lat, 50)),
            "p95": float(np.percentile(lat, 95)),
            "max": float(lat.max()),
        }

    def summary(self) -> dict[str, object]:
        rate = self.rate_hz()
        lat = self.latency()
        now = self.clock()
        with self._lock:
            self._trim(now)
            return {
                "frames_in": self.frames_in,
                "frames_out": self.frames_out,
                "dropped": self.dropped,
                "rejected": dict(self.rejected_by_reason),
                "rate_hz": rate,
                "latency_s": lat,
                "recent_problems": len(self._recent_problems),
                "error": self._error,
                "state": self._state,
                "extra": dict(self._extra),
            }

    def level(self) -> tuple[int, str]:
        """(level, message): ERROR if set_error; WARN while a warning is set (its message); OK with the lifecycle
        state of a managed node that is not active; WARN on drops/rejections in the window; else OK (the rate)."""
        s = self.summary()
        if s["error"]:
            return ERROR, str(s["error"])
        warnings = self.warnings()
        if warnings:
            return WARN, "; ".join(warnings)
        if s["state"] and s["state"] != "active":
            return OK, str(s["state"])
        if s["recent_problems"]:
            n_rej = sum(s["rejected"].values())  # type: ignore[union-attr]
            last = s["extra"].get("last rejection")  # type: ignore[union-attr]
            tail = f"; last rejection: {last}" if n_rej and last else ""
            return (
                WARN,
                f"{n_rej} rejected, {s['dropped']} dropped in total; problems in the last {self.window_s:g} s{tail}",
            )
        if s["frames_in"] == 0 and s["frames_out"] == 0:
            return OK, "waiting for input"
        return OK, f"{s['rate_hz']:.1f} Hz"

    def to_status(self) -> DiagnosticStatus:
        s = self.summary()
        level, message = self.level()
        lat = s["latency_s"]
        values = [
            ("frames in", s["frames_in"]),
            ("frames out", s["frames_out"]),
            ("dropped", s["dropped"]),
            ("rejected", sum(s["rejected"].values())),  # type: ignore[union-attr]
            ("rate (Hz)", f"{s['rate_hz']:.2f}"),
            ("latency mean (ms)", f"{lat['mean'] * 1e3:.1f}"),  # type: ignore[index]
            ("latency p95 (ms)", f"{lat['p95'] * 1e3:.1f}"),  # type: ignore[index]
            ("latency max (ms)", f"{lat['max'] * 1e3:.1f}"),  # type: ignore[index]
        ]
        if s["state"]:
            values.append(("lifecycle state", s["state"]))
        values += [(f"rejected: {k}", v) for k, v in sorted(s["rejected"].items())]  # type: ignore[union-attr]
        values += [(str(k), v) for k, v in s["extra"].items()]  # type: ignore[union-attr]
        return DiagnosticStatus(
            level=bytes([level]),
            name=self.name,
            message=message,
            hardware_id=self.hardware_id,
            values=[KeyValue(key=k, value=str(v)) for k, v in values],
        )

    def to_array(self, stamp_ns: int) -> DiagnosticArray:
        from workcell.ros.conversions import make_header

        return DiagnosticArray(header=make_header(frame_id="", stamp_ns=stamp_ns), status=[self.to_status()])


def status_values(status: DiagnosticStatus) -> dict[str, str]:
    """The key/value pairs of a DiagnosticStatus as a dict (for tests and tools)."""
    return {kv.key: kv.value for kv in status.values}


class DiagnosticsPublisher:
    """Publishes a node's ``NodeStats`` on /diagnostics every ``period_s`` (steady time: the status keeps coming
    when a simulated clock stops), and at once on ``publish()`` (a state change: stale input, a time jump).

    before_publish: called before each status is built (e.g. to copy the lifecycle state into the stats).
    """

    def __init__(
        self,
        node,
        stats: NodeStats,
        period_s: float = 1.0,  # noqa: ANN001 - rclpy Node
        before_publish: Callable[[], None] | None = None,
    ) -> None:
        from rclpy.clock import Clock, ClockType

        from workcell.ros.qos import reliable_qos

        self.node = node
        self.stats = stats
        self.before_publish = before_publish
        self._pub = node.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, reliable_qos(10))
        self.timer = node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> None:
        """Publish the current status now."""
        if self.before_publish is not None:
            self.before_publish()
        self._pub.publish(self.stats.to_array(self.node.get_clock().now().nanoseconds))


def attach_diagnostics(
    node,
    stats: NodeStats,
    period_s: float = 1.0,  # noqa: ANN001 - rclpy Node
    before_publish: Callable[[], None] | None = None,
) -> DiagnosticsPublisher:
    """Publish ``stats`` on /diagnostics every ``period_s`` from ``node`` (an rclpy Node).

    Returns the DiagnosticsPublisher (``publish()`` sends a status at once). The publisher is reliable, depth 10
    (as diagnostic_updater does).
    """
    return DiagnosticsPublisher(node, stats, period_s, before_publish)
