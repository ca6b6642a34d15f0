"""The few rclpy-aware helpers the recorder and player share.

QoS profiles between rclpy's QoSProfile and the plain dicts stored in bags
(workcell.bags.qos_yaml), and message classes from type names.
"""

from __future__ import annotations

import importlib
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from workcell.bags.qos_yaml import QosDict
from workcell.errors import BagError


def _duration(d: Any) -> dict[str, int]:
    ns = int(getattr(d, "nanoseconds", 0))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_to_dict(q: QoSProfile) -> QosDict:
    """An rclpy QoSProfile (e.g. a publisher's offer) as rosbag2 stores it."""
    return {
        "history": q.history.name.lower(),
        "depth": int(q.depth),
        "reliability": q.reliability.name.lower(),
        "durability": q.durability.name.lower(),
        "deadline": _duration(q.deadline),
        "lifespan": _duration(q.lifespan),
        "liveliness": q.liveliness.name.lower(),
        "liveliness_lease_duration": _duration(q.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    }


def dict_to_qos(d: QosDict) -> QoSProfile:
    """A profile dict from a bag (or an override file) as an rclpy QoSProfile.

    Deadline, lifespan and lease are left at the defaults (no constraint): a player or
    recorder should not inherit timing contracts it cannot honour.
    """
    history = HistoryPolicy.KEEP_ALL if d.get("history") == "keep_all" else HistoryPolicy.KEEP_LAST
    return QoSProfile(
        history=history,
        depth=max(1, int(d.get("depth", 10) or 10)),
        reliability=ReliabilityPolicy.RELIABLE if d.get("reliability") == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if d.get("durability") == "transient_local" else DurabilityPolicy.VOLATILE
        ),
        liveliness=LivelinessPolicy.AUTOMATIC,
    )


def message_class(type_name: str) -> type:
    """'pkg/msg/Type' -> the generated Python class (raises BagError if not importable)."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise BagError(f"cannot record type {type_name!r}: not 'package/msg/Type'")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError) as exc:
        raise BagError(f"message type {type_name} is not installed here: {exc}") from None


