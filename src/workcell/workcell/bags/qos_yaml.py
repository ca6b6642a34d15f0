"""QoS profiles as rosbag2 (metadata version 9) stores them, and the recorder's choice.

A profile is a plain dict, the shape rosbag2 writes into ``metadata.yaml`` and, as a YAML
string, into each MCAP channel's ``offered_qos_profiles`` metadata::

    {history: keep_last, depth: 5, reliability: best_effort, durability: volatile,
     deadline: {sec: 0, nsec: 0}, lifespan: {...}, liveliness: automatic,
     liveliness_lease_duration: {...}, avoid_ros_namespace_conventions: false}

Pure Python (PyYAML); the conversion to and from rclpy's QoSProfile lives in the nodes.
"""

from __future__ import annotations

from typing import Any

import yaml

from workcell.errors import BagError

QosDict = dict[str, Any]

HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
LIVELINESS = ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown", "best_available")
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


def make_qos(
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "keep_last",
    depth: int = 10,
) -> QosDict:
    """A profile dict with infinite (unset) deadline/lifespan/lease, automatic liveliness."""
    zero = {"sec": 0, "nsec": 0}
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(zero),
        "lifespan": dict(zero),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(zero),
        "avoid_ros_namespace_conventions": False,
    }


def sensor_qos_dict(depth: int = 5) -> QosDict:
    """qos_profile_sensor_data: best effort, volatile, keep last ``depth``."""
    return make_qos("best_effort", "volatile", "keep_last", depth)


def latched_qos_dict(depth: int = 1) -> QosDict:
    """/tf_static and label_info: reliable, transient local, keep last ``depth``."""
    return make_qos("reliable", "transient_local", "keep_last", depth)


def _name(value: Any, names: tuple[str, ...], field: str) -> str:
    if isinstance(value, int) and not isinstance(value, bool):  # metadata version <= 8 wrote ints
        if 0 <= value < len(names):
            return names[value]
    elif isinstance(value, str) and value.lower() in names:
        return value.lower()
    raise BagError(f"invalid QoS {field}: {value!r}")


def normalise(profile: dict[str, Any]) -> QosDict:
    """Validate a profile dict (from a bag or an override file) and fill in defaults."""
    if not isinstance(profile, dict):
        raise BagError(f"a QoS profile must be a mapping, got {type(profile).__name__}")
    out = make_qos()
    out["history"] = _name(profile.get("history", "keep_last"), HISTORY, "history")
    out["reliability"] = _name(profile.get("reliability", "reliable"), RELIABILITY, "reliability")
    out["durability"] = _name(profile.get("durability", "volatile"), DURABILITY, "durability")
    out["liveliness"] = _name(profile.get("liveliness", "automatic"), LIVELINESS, "liveliness")
    try:
        out["depth"] = int(profile.get("depth", 10))
        for key in _DURATIONS:
            d = profile.get(key) or {}
            out[key] = {"sec": int(d.get("sec", 0)), "nsec": int(d.get("nsec", 0))}
    except (TypeError, ValueError, AttributeError) as exc:
        raise BagError(f"invalid QoS profile {profile!r}: {exc}") from None
    out["avoid_ros_namespace_conventions"] = bool(profile.get("avoid_ros_namespace_conventions", False))
    return out


def dump_profiles(profiles: list[QosDict]) -> str:
    """The YAML string rosbag2 puts into a channel's ``offered_qos_profiles``."""
    if not profiles:
        return ""
    return yaml.safe_dump([normalise(p) for p in profiles], default_flow_style=False, sort_keys=False).strip()


def load_profiles(text: str | list | None) -> list[QosDict]:
    """Parse ``offered_qos_profiles`` (YAML string of metadata v8 channels, or a v9 list)."""
    if not text:
        return []
    if isinstance(text, str):
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise BagError(f"offered_qos_profiles is not valid YAML: {exc}") from None
    else:
        data = text
    if data is None:
        return []
    if not isinstance(data, list):
        raise BagError("offered_qos_profiles must be a list of profiles")
    return [normalise(p) for p in data]


def adapt_request(offers: list[QosDict], depth: int) -> tuple[QosDict, list[str]]:
    """The profile a recorder requests so that it matches every offering publisher.

    Reliable only where every publisher offers reliable; transient local only where every
    publisher offers it (rosbag2's rule). Returns the profile and warnings for mixed offers.
    """
    warnings: list[str] = []
    if not offers:
        return make_qos("best_effort", "volatile", "keep_last", depth), ["no publisher yet: requesting best effort"]
    rel = [o["reliability"] for o in offers]
    dur = [o["durability"] for o in offers]
    reliability = "reliable" if all(r == "reliable" for r in rel) else "best_effort"
    durability = "transient_local" if all(d == "transient_local" for d in dur) else "volatile"
    if reliability == "best_effort" and any(r == "reliable" for r in rel):
        warnings.append("some but not all publishers offer reliable: subscribing best effort")
    if durability == "volatile" and any(d == "transient_local" for d in dur):
        warnings.append("some but not all publishers offer transient local: latched messages may be missed")
    return make_qos(reliability, durability, "keep_last", depth), warnings


def adapt_offer(recorded: list[QosDict]) -> QosDict:
    """The profile a player offers: the recorded one where all publishers agreed, else reliable."""
    if not recorded:
        return make_qos("reliable", "volatile", "keep_last", 10)
    first = recorded[0]
    same = all(
        p["reliability"] == first["reliability"] and p["durability"] == first["durability"] for p in recorded
    )
    if not same:
        return make_qos("reliable", "volatile", "keep_last", 10)
    depth = max(1, int(first.get("depth", 10)) or 10)
    return make_qos(first["reliability"], first["durability"], "keep_last", depth)
