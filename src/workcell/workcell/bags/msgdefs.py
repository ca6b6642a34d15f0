"""Message definition text and type hashes for MCAP schemas, as rosbag2 writes them.

rosbag2 stores, per message type, the ``.msg`` text of the type followed by the text of
every type it depends on, each introduced by a line of 80 ``=`` and ``MSG: pkg/Type``
(encoding ``ros2msg``). The files come from ``<prefix>/share/<pkg>/msg/<Type>.msg`` of the
ament index (AMENT_PREFIX_PATH), exactly where rosbag2 looks. The type hash (RIHS01) comes
from the ``.json`` type description installed beside it. Pure Python: no rclpy.
"""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

DELIMITER = "=" * 80 + "\n"
_TYPENAME = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$")
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring".split()
)


@dataclass(frozen=True)
class MessageDefinition:
    """Schema of one message type: ``encoding`` is 'ros2msg' (or '' when unknown)."""

    type_name: str  # e.g. sensor_msgs/msg/Image
    encoding: str
    text: str


def _prefixes() -> list[Path]:
    parts = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in parts:
        parts.append(sys.prefix)
    return [Path(p) for p in parts]


def _share_file(package: str, name: str, ext: str) -> Path | None:
    for prefix in _prefixes():
        path = prefix / "share" / package / "msg" / f"{name}{ext}"
        if path.is_file():
            return path
    return None


def _dependencies(text: str, package: str) -> list[str]:
    deps: set[str] = set()
    for match in _FIELD_TYPE.finditer(text):
        name = match.group(1)
        if name in _PRIMITIVES:
            continue
        deps.add(name if "/" in name else f"{package}/{name}")
    return sorted(deps)


@lru_cache(maxsize=256)
def message_definition(type_name: str) -> MessageDefinition:
    """The full definition text of ``type_name`` ('pkg/msg/Type'), as rosbag2 writes it.

    Returns encoding '' and empty text where a definition file cannot be found (rosbag2
    then also leaves the schema empty); that never stops a recording.
    """
    seen: set[str] = set()

    def load(name: str, depth: int) -> str:
        match = _TYPENAME.match(name)
        if match is None or depth <= 0:
            raise LookupError(name)
        package, short = match.group(1), match.group(2)
        path = _share_file(package, short, ".msg")
        if path is None:
            raise LookupError(name)
        text = path.read_text(encoding="utf-8")
        out = text
        for dep in _dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + "MSG: " + dep + "\n" + load(dep, depth - 1)
        return out

    try:
        return MessageDefinition(type_name, "ros2msg", load(type_name, 50))
    except LookupError:
        return MessageDefinition(type_name, "", "")


@lru_cache(maxsize=256)
def type_hash(type_name: str) -> str:
    """RIHS01 type hash of 'pkg/msg/Type' from its installed type description, or ''."""
    match = _TYPENAME.match(type_name)
    if match is None:
        return ""
    path = _share_file(match.group(1), match.group(2), ".json")
    if path is None:
        return ""
    try:
        hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    except (OSError, ValueError):
        return ""
    full = f"{match.group(1)}/msg/{match.group(2)}"
    for entry in hashes:
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""
