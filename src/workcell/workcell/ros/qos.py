"""QoS profiles of the ROS contract (docs/ros-contract.md).

- camera images and perception outputs: ``sensor_qos()`` = qos_profile_sensor_data
  (best effort, volatile, keep last 5);
- ``/tf_static`` and ``label_info``: ``latched_qos()`` (reliable, transient local, depth 1);
- commands, recorders that must not miss frames: ``reliable_qos(depth)``.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from workcell.constants import LATCHED_QOS_DEPTH, SENSOR_QOS_DEPTH


def sensor_qos(depth: int = SENSOR_QOS_DEPTH) -> QoSProfile:
    """qos_profile_sensor_data: best effort, volatile, keep last ``depth`` (5)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def latched_qos(depth: int = LATCHED_QOS_DEPTH) -> QoSProfile:
    """Reliable + transient local, keep last ``depth`` (1): a late subscriber gets the last value."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def reliable_qos(depth: int = 10) -> QoSProfile:
    """Reliable, volatile, keep last ``depth``."""
    if depth < 1:
        raise ValueError(f"QoS depth must be >= 1, got {depth}")
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def _policy_name(value: object) -> str:
    name = getattr(value, "name", str(value))
    return str(name).lower()


def describe_qos(profile: QoSProfile) -> str:
    """One line for logs, e.g. ``best_effort volatile keep_last(5)``."""
    history = _policy_name(profile.history)
    if profile.history == HistoryPolicy.KEEP_LAST:
        history = f"keep_last({profile.depth})"
    elif profile.history != HistoryPolicy.KEEP_ALL:
        history = ""  # QoS of a remote endpoint from the graph: the history is not discovered
    return f"{_policy_name(profile.reliability)} {_policy_name(profile.durability)} {history}".strip()


def qos_compatible(publisher: QoSProfile, subscriber: QoSProfile) -> tuple[bool, str]:
    """Whether a subscription with ``subscriber`` QoS receives from ``publisher``.

    DDS request/offered rules for the two policies that matter here: a reliable
    subscriber does not match a best-effort publisher, and a transient-local subscriber
    does not match a volatile publisher. Returns (ok, reason); reason is '' when ok.
    """
    if subscriber.reliability == ReliabilityPolicy.RELIABLE and publisher.reliability == ReliabilityPolicy.BEST_EFFORT:
        return False, "subscriber requests reliable, publisher offers best effort"
    if (
        subscriber.durability == DurabilityPolicy.TRANSIENT_LOCAL
        and publisher.durability == DurabilityPolicy.VOLATILE
    ):
        return False, "subscriber requests transient local, publisher offers volatile"
    return True, ""
