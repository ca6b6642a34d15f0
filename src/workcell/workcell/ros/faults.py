"""What a perception node notices about its input stream, without rclpy (unit tested on its own).

- ``StaleInputWatch``: no frame for ``after_s`` seconds of steady time makes the input stale; the next frame
  ends the gap. The node turns both edges into a log line and a /diagnostics warning ("stale input").
- ``TimeJumpGuard``: a frame stamp older than the previous one by more than ``back_s`` (a looped bag,
  use_sim_time set back), a stamp further ahead than ``forward_s`` (where the node cares), or a jump of the
  ROS clock itself (reported by rclpy's clock jump callback) means the recurrent state and the ids of the
  frames before it must not be carried over: ``check(stamp)`` returns the reason once, and the node resets.
- ``qos_fix``: the one-line advice for an incompatible-QoS event (which QoS the topic needs).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class StaleInputWatch:
    """Tracks the time since the last input frame (steady time; ``clock`` injectable for tests).

    Nothing is stale before the first frame (a node may start before its camera): ``check`` reports a gap
    only after a frame has arrived since ``reset()``.
    """

    def __init__(self, after_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.after_s = float(after_s)
        self.clock = clock
        self._last: float | None = None
        self._stale = False
        self.gaps = 0
        self._lock = threading.Lock()

    def reset(self) -> None:
        """Forget the last frame (on activation / deactivation)."""
        with self._lock:
            self._last, self._stale = None, False

    @property
    def stale(self) -> bool:
        return self._stale

    def silence_s(self) -> float:
        """Seconds since the last frame (0 before the first)."""
        with self._lock:
            return 0.0 if self._last is None else self.clock() - self._last

    def arrived(self) -> float | None:
        """A frame arrived; returns the length of the gap (s) when this frame ends a stale period, else None."""
        now = self.clock()
        with self._lock:
            gap = now - self._last if self._stale and self._last is not None else None
            self._last, self._stale = now, False
            return gap

    def check(self) -> float | None:
        """Returns the silence (s) when the input has just become stale, else None (call it periodically)."""
        now = self.clock()
        with self._lock:
            if self._stale or self._last is None or now - self._last <= self.after_s:
                return None
            self._stale = True
            self.gaps += 1
            return now - self._last


class TimeJumpGuard:
    """Decides when a stream of frame stamps has jumped (thread-safe).

    back_s: a stamp older than the previous one by more than this is a jump back (0: any step back).
    forward_s: a stamp newer than the previous one by more than this is a jump forward (None: never).
    """

    def __init__(self, back_s: float = 0.0, forward_s: float | None = None) -> None:
        self.back_ns = int(round(float(back_s) * 1e9))
        self.forward_ns = None if forward_s is None else int(round(float(forward_s) * 1e9))
        self.count = 0
        self.last_reason = ""
        self._last: int | None = None
        self._pending: str | None = None
        self._lock = threading.Lock()

    def forget(self) -> None:
        """Start afresh (after a reset of the node's state): the next stamp is never a jump."""
        with self._lock:
            self._last, self._pending = None, None

    def clock_jumped(self, delta_ns: int, reason: str | None = None) -> bool:
        """The ROS clock jumped by ``delta_ns`` (``reason``: another description, e.g. a change of time source):
        the next frame resets the state. Ignored (False) while no frame has been seen since the last reset (there
        is nothing to carry over)."""
        with self._lock:
            if self._last is None:
                return False
            self._pending = reason or f"ROS clock jumped {delta_ns / 1e9:+.3f} s"
            return True

    def check(self, stamp_ns: int) -> str | None:
        """Record ``stamp_ns``; returns the reason when the state must be reset before this frame, else None."""
        with self._lock:
            reason = self._pending
            self._pending = None
            if reason is None and self._last is not None:
                d = int(stamp_ns) - self._last
                if d < -self.back_ns:
                    reason = f"input stamp went back {-d / 1e9:.3f} s"
                elif self.forward_ns is not None and d > self.forward_ns:
                    reason = f"input stamp jumped forward {d / 1e9:.3f} s"
            self._last = int(stamp_ns)
            if reason is not None:
                self.count += 1
                self.last_reason = reason
            return reason


def qos_fix(side: str, topic: str, policy: str, ours: str, hint: str = "") -> str:
    """One line for an incompatible-QoS event.

    side: "publisher" (a subscriber of our topic requests what we do not offer) or "subscription" (a publisher
    of a topic we read offers less than we request). policy: the incompatible policy's name (RELIABILITY, ...).
    ours: our endpoint's QoS (workcell.ros.qos.describe_qos). hint: the fix on our side, if there is one.
    """
    policy = policy.upper()
    if side == "publisher":
        need = {
            "RELIABILITY": f"{topic} is published {ours}: subscribe best effort (qos_profile_sensor_data)",
            "DURABILITY": f"{topic} is published {ours}: subscribe volatile",
        }.get(policy, f"{topic} is published {ours}: subscribe with a QoS it offers")
        text = f"a subscriber of {topic} requests an incompatible {policy} and receives nothing; {need}"
    else:
        need = {
            "RELIABILITY": f"this node subscribes {ours}: publish {topic} reliable",
            "DURABILITY": f"this node subscribes {ours}: publish {topic} transient local",
        }.get(policy, f"this node subscribes {ours}: publish {topic} with a QoS that offers it")
        text = f"a publisher of {topic} offers an incompatible {policy}, nothing is received from it; {need}"
    return f"{text}{f' ({hint})' if hint else ''}"
