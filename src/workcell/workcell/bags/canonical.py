"""Canonical CDR bytes: the same message always gives the same bytes.

rclpy's serialiser (Fast CDR) leaves the alignment padding between fields uninitialised,
so two processes serialising equal messages can produce different bytes (seen: pieces of
old strings in the padding after a header's frame_id). The replay promises byte-identical
output bags for the same input and seed, so its outputs go through rosbags' pure-Python
CDR codec, which writes zero padding: decode (padding ignored) and encode again. Types
missing from rosbags' Jazzy store (vision_msgs, workcell_msgs) are registered from their
installed .msg definitions. Pure Python: no rclpy.
"""

from __future__ import annotations

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from workcell.bags.msgdefs import message_definition
from workcell.errors import BagError


class CdrCanonicaliser:
    """``canonical(data, type_name)`` -> the CDR bytes of the same message, zero padded."""

    def __init__(self) -> None:
        self.store = get_typestore(Stores.ROS2_JAZZY)

    def _ensure(self, type_name: str) -> None:
        if type_name in self.store.types:
            return
        definition = message_definition(type_name)
        if not definition.text:
            raise BagError(f"no message definition for {type_name} (is the package installed?)")
        types = get_types_from_msg(definition.text, type_name)
        self.store.register({k: v for k, v in types.items() if k not in self.store.types})

    def canonical(self, data: bytes, type_name: str) -> bytes:
        self._ensure(type_name)
        msg = self.store.deserialize_cdr(data, type_name)
        return bytes(self.store.serialize_cdr(msg, type_name))
