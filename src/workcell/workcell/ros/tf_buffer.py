"""A small TF buffer: tf2_ros is not available from the wheels.

Fed with tf2_msgs/TFMessage from ``/tf`` (moving, kept for ``cache_s`` seconds) and
``/tf_static`` (kept forever), it looks up ``T_target_source`` (maps source-frame points
to the target frame) by composing the edges of the frame tree, for the latest common time
or for a given time (per edge: the nearest stored transform, within ``tolerance_ns``).

The buffer itself needs no node: ``TfBuffer.add_message(msg, static)`` takes the messages;
``TfListener(node, buffer)`` is the thin helper that subscribes a node to both topics
(``/tf_static`` with transient-local QoS so a late node still gets the static transforms).

Example::

    self.tf = TfBuffer()
    TfListener(self, self.tf)
    ...
    T_world_camera = self.tf.lookup("world", "camera_color_optical_frame", stamp_ns)
"""

from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass

import numpy as np

from workcell.errors import InputError


class TransformError(InputError):
    """A transform between two frames is unknown (no path, or no data near the time)."""


@dataclass
class _Edge:
    """Transforms parent <- child over time: sorted stamps and their 4x4 matrices."""

    parent: str
    static: bool
    stamps: list[int]
    mats: list[np.ndarray]


class TfBuffer:
    """Transforms by child frame; each child has one parent (TF is a tree).

    cache_s: how long dynamic transforms are kept (seconds before the newest one).
    """

    def __init__(self, cache_s: float = 10.0) -> None:
        self.cache_ns = int(cache_s * 1e9)
        self._edges: dict[str, _Edge] = {}
        self._lock = threading.Lock()

    # --- feeding ------------------------------------------------------------------------------
    def set_transform(
        self, T_parent_child: np.ndarray, parent: str, child: str, stamp_ns: int, static: bool = False
    ) -> None:
        """Store ``T_parent_child`` (4x4). A child that changes parent is re-parented."""
        parent, child = _strip(parent), _strip(child)
        if not parent or not child:
            raise TransformError(f"transform with an empty frame id (parent={parent!r}, child={child!r})")
        if parent == child:
            raise TransformError(f"transform from frame {child!r} to itself")
        T = np.asarray(T_parent_child, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise TransformError(f"transform {parent} <- {child} is not a finite 4x4 matrix")
        with self._lock:
            edge = self._edges.get(child)
            if edge is None or edge.parent != parent or edge.static != static:
                edge = _Edge(parent=parent, static=static, stamps=[], mats=[])
                self._edges[child] = edge
            if static:
                edge.stamps, edge.mats = [int(stamp_ns)], [T]
                return
            i = bisect.bisect_left(edge.stamps, int(stamp_ns))
            if i < len(edge.stamps) and edge.stamps[i] == int(stamp_ns):
                edge.mats[i] = T
            else:
                edge.stamps.insert(i, int(stamp_ns))
                edge.mats.insert(i, T)
            cutoff = edge.stamps[-1] - self.cache_ns
            k = bisect.bisect_left(edge.stamps, cutoff)
            if k:
                del edge.stamps[:k], edge.mats[:k]

    def add_message(self, msg, static: bool = False) -> int:  # noqa: ANN001 (tf2_msgs/TFMessage)
        """Store every TransformStamped of a TFMessage; returns how many were stored.

        Invalid transforms (zero quaternion, empty frame) raise TransformError after the
        valid ones are stored.
        """
        from workcell.ros.conversions import stamp_to_ns, transform_to_matrix

        n, errors = 0, []
        for ts in msg.transforms:
            try:
                T = transform_to_matrix(ts.transform)
                self.set_transform(T, ts.header.frame_id, ts.child_frame_id, stamp_to_ns(ts.header.stamp), static)
                n += 1
            except InputError as exc:
                errors.append(str(exc))
        if errors:
            raise TransformError(f"{len(errors)} invalid transform(s) in TF message: {errors[0]}")
        return n

    # --- queries ------------------------------------------------------------------------------
    def frames(self) -> set[str]:
        with self._lock:
            return set(self._edges) | {e.parent for e in self._edges.values()}

    def _chain(self, frame: str) -> list[str]:
        """frame, its parent, ..., the root."""
        chain = [frame]
        seen = {frame}
        while chain[-1] in self._edges:
            p = self._edges[chain[-1]].parent
            if p in seen:
                raise TransformError(f"TF loop through frame {p!r}")
            chain.append(p)
            seen.add(p)
        return chain

    def _edge_at(self, child: str, stamp_ns: int | None, tolerance_ns: int) -> tuple[np.ndarray, int | None]:
        edge = self._edges[child]
        if edge.static:
            return edge.mats[0], None
        if stamp_ns is None:
            return edge.mats[-1], edge.stamps[-1]
        i = bisect.bisect_left(edge.stamps, stamp_ns)
        best = min((j for j in (i - 1, i) if 0 <= j < len(edge.stamps)), key=lambda j: abs(edge.stamps[j] - stamp_ns))
        if abs(edge.stamps[best] - stamp_ns) > tolerance_ns:
            raise TransformError(
                f"no transform {edge.parent} <- {child} within {tolerance_ns / 1e6:g} ms of {stamp_ns} "
                f"(nearest at {edge.stamps[best]})"
            )
        return edge.mats[best], edge.stamps[best]

    def lookup(
        self, target: str, source: str, stamp_ns: int | None = None, tolerance_ns: int = 100_000_000
    ) -> np.ndarray:
        """``T_target_source`` (4x4): maps points in ``source`` to ``target``.

        stamp_ns None: the latest transform of every edge. Otherwise for each dynamic edge
        the stored transform nearest to ``stamp_ns`` (TransformError when none is within
        ``tolerance_ns``; static edges hold at all times).
        """
        return self.lookup_with_stamp(target, source, stamp_ns, tolerance_ns)[0]

    def lookup_with_stamp(
        self, target: str, source: str, stamp_ns: int | None = None, tolerance_ns: int = 100_000_000
    ) -> tuple[np.ndarray, int | None]:
        """As ``lookup``; also returns the oldest dynamic stamp used (None if all static)."""
        target, source = _strip(target), _strip(source)
        with self._lock:
            if target == source:
                return np.eye(4), None
            known = set(self._edges) | {e.parent for e in self._edges.values()}
            for f in (target, source):
                if f not in known:
                    raise TransformError(f"frame {f!r} is unknown (known frames: {sorted(known)})")
            up_src, up_tgt = self._chain(source), self._chain(target)
            common = next((f for f in up_src if f in set(up_tgt)), None)
            if common is None:
                raise TransformError(
                    f"frames {target!r} and {source!r} are not connected (roots {up_tgt[-1]!r} and {up_src[-1]!r})"
                )
            stamps: list[int] = []
            # T_common_source = T_common_a ... T_b_source
            T_common_source = np.eye(4)
            for child in up_src[: up_src.index(common)]:
                M, st = self._edge_at(child, stamp_ns, tolerance_ns)
                T_common_source = M @ T_common_source
                if st is not None:
                    stamps.append(st)
            T_common_target = np.eye(4)
            for child in up_tgt[: up_tgt.index(common)]:
                M, st = self._edge_at(child, stamp_ns, tolerance_ns)
                T_common_target = M @ T_common_target
                if st is not None:
                    stamps.append(st)
        return np.linalg.inv(T_common_target) @ T_common_source, (min(stamps) if stamps else None)

    def can_transform(
        self, target: str, source: str, stamp_ns: int | None = None, tolerance_ns: int = 100_000_000
    ) -> bool:
        try:
            self.lookup(target, source, stamp_ns, tolerance_ns)
        except TransformError:
            return False
        return True


def _strip(frame: str) -> str:
    """TF frame ids carry no leading slash (tf2 strips it)."""
    return str(frame).lstrip("/")


class TfListener:
    """Subscribes ``node`` to /tf and /tf_static and feeds ``buffer``.

    /tf is subscribed best effort (matches reliable and best-effort publishers), depth 100;
    /tf_static reliable + transient local, depth 100 (as tf2_ros does).
    Invalid transforms are logged (a warning at most every 5 s) and counted in
    ``self.rejected``; the listener keeps running.
    """

    def __init__(
        self,
        node,
        buffer: TfBuffer,
        tf_topic: str | None = None,  # noqa: ANN001 (rclpy Node)
        tf_static_topic: str | None = None,
    ) -> None:
        from tf2_msgs.msg import TFMessage

        from workcell.constants import TOPIC_TF, TOPIC_TF_STATIC
        from workcell.ros.qos import latched_qos, sensor_qos

        self.node = node
        self.buffer = buffer
        self.rejected = 0
        self._subs = [
            node.create_subscription(TFMessage, tf_topic or TOPIC_TF, lambda m: self._on(m, False), sensor_qos(100)),
            node.create_subscription(
                TFMessage, tf_static_topic or TOPIC_TF_STATIC, lambda m: self._on(m, True), latched_qos(100)
            ),
        ]

    def destroy(self) -> None:
        """Destroy the two subscriptions (a managed node's cleanup)."""
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []

    def _on(self, msg, static: bool) -> None:  # noqa: ANN001
        try:
            self.buffer.add_message(msg, static=static)
        except TransformError as exc:
            self.rejected += 1
            self.node.get_logger().warning(f"TF: {exc}", throttle_duration_sec=5.0)
