"""The robot's joint state at a camera frame's stamp, from the sensor_msgs/JointState messages around it.

Both the live node (dreamup3d_perception, from ``/joint_states``) and ``workcell replay`` (from a bag) keep the
messages by stamp in a ``JointStateHistory`` and ask it for the robot's state at each frame. A driver may publish
its joints in several messages on one topic (the arm's seven in one, the gripper's fingers in another): each
joint's position comes from the message nearest the frame's stamp that carries it, and every message used lies
within the tolerance of the frame.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from workcell.constants import PANDA_JOINTS
from workcell.records import RobotState

if TYPE_CHECKING:  # the module imports no ROS package itself, so workcell.bags can use it without one loaded
    from sensor_msgs.msg import JointState


@dataclass
class JointStateWindow:
    """The joint states within the tolerance of one frame's stamp, nearest first, and the stamp offset of the
    nearest message of all (None when there was none at all), for the reason a frame goes without."""

    messages: list[JointState]
    nearest_offset_ns: int | None
    tolerance_ns: int

    def robot_state(self, T_world_base: np.ndarray, joint_names: Sequence[str] = PANDA_JOINTS) -> RobotState | None:
        """RobotState (positions in ``joint_names`` order) merged from the window's messages, each joint from the
        nearest message that lists it with a finite position; None where a joint is in none of them."""
        from workcell.ros.conversions import joint_states_to_robot_state

        return joint_states_to_robot_state(self.messages, T_world_base, joint_names)

    def problem(self, topic: str, joint_names: Sequence[str] = PANDA_JOINTS) -> str:
        """Why the window gives no robot state (a log line's and /diagnostics' reason)."""
        if self.nearest_offset_ns is None:
            return f"no joint state on {topic} yet"
        if not self.messages:
            return (
                f"the nearest joint state is {self.nearest_offset_ns / 1e6:+.0f} ms from the frame "
                f"(tolerance {self.tolerance_ns / 1e6:g} ms)"
            )
        listed = {n for m in self.messages if len(m.name) == len(m.position) for n in m.name}
        missing = [n for n in joint_names if n not in listed]
        if missing:
            return f"the joint states within {self.tolerance_ns / 1e6:g} ms lack {', '.join(missing)}"
        return "the joint states' positions do not match their names or are not finite"


class JointStateHistory:
    """Joint-state messages sorted by stamp (messages may arrive out of order). ``maxlen`` keeps only the newest
    (a live topic); ``decode`` turns a stored item into a JointState when asked for (a bag keeps them serialised,
    so a long recording stays small)."""

    def __init__(self, maxlen: int | None = None, decode: Callable[[Any], JointState] | None = None) -> None:
        self.maxlen = maxlen
        self._decode = decode
        self.stamps: list[int] = []
        self._items: list[Any] = []

    def __len__(self) -> int:
        return len(self.stamps)

    def clear(self) -> None:
        self.stamps.clear()
        self._items.clear()

    def add(self, stamp_ns: int, item: Any) -> None:
        """Store a JointState (or its serialised form, with ``decode``) under its header stamp."""
        i = bisect.bisect_right(self.stamps, stamp_ns)
        self.stamps.insert(i, int(stamp_ns))
        self._items.insert(i, item)
        if self.maxlen is not None and len(self.stamps) > self.maxlen:
            del self.stamps[0], self._items[0]

    def add_message(self, msg: JointState) -> None:
        from workcell.ros.conversions import stamp_to_ns

        self.add(stamp_to_ns(msg.header.stamp), msg)

    def window(self, stamp_ns: int, tolerance_ns: int, max_messages: int = 16) -> JointStateWindow:
        """The messages within ``tolerance_ns`` of ``stamp_ns``, nearest first (at most ``max_messages``)."""
        n = len(self.stamps)
        if n == 0:
            return JointStateWindow([], None, int(tolerance_ns))
        hi = bisect.bisect_left(self.stamps, stamp_ns)
        lo = hi - 1
        order: list[int] = []
        while len(order) < max_messages and (lo >= 0 or hi < n):
            d_lo = stamp_ns - self.stamps[lo] if lo >= 0 else None
            d_hi = self.stamps[hi] - stamp_ns if hi < n else None
            if d_hi is None or (d_lo is not None and d_lo <= d_hi):
                j, d = lo, d_lo
                lo -= 1
            else:
                j, d = hi, d_hi
                hi += 1
            if order and d > tolerance_ns:  # the rest lie farther still
                break
            order.append(j)
        nearest = self.stamps[order[0]] - int(stamp_ns)
        within = [j for j in order if abs(self.stamps[j] - stamp_ns) <= tolerance_ns]
        msgs = [self._decode(self._items[j]) if self._decode else self._items[j] for j in within]
        return JointStateWindow(msgs, nearest, int(tolerance_ns))
