"""RGB-D frames from a bag: colour + aligned depth paired by stamp, camera_info, TF.

:class:`FrameAssembler` takes a bag's messages one at a time (in log-time order) and hands
back each :class:`workcell.records.RGBDFrame` as soon as its colour and depth images (same
header stamp), a camera_info and -- where TF allows -- ``T_world_camera`` (``world`` -> the
colour image's frame, composed from /tf_static and /tf) are known. The replay and the
planner (goal frames from a bag) use it; :func:`iter_rgbd_frames` reads a whole bag.
Topic names default to the realsense-ros ones of workcell.constants. Uses rclpy's
deserialisation only (no DDS).
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from workcell.bags.reader import BagMessage, BagReader
from workcell.constants import (
    FRAME_WORLD,
    TOPIC_COLOR_IMAGE,
    TOPIC_DEPTH_IMAGE,
    TOPIC_RGBD_INFO,
    TOPIC_TF,
    TOPIC_TF_STATIC,
)
from workcell.errors import InputError
from workcell.records import RGBDFrame

NO_WORLD_TF = "frames without a world transform (T_world_camera = None)"


@dataclass
class FrameConfig:
    """Where the frames come from."""

    color_topic: str = TOPIC_COLOR_IMAGE
    depth_topic: str = TOPIC_DEPTH_IMAGE
    info_topic: str = TOPIC_RGBD_INFO
    world_frame: str = FRAME_WORLD
    max_stamp_skew_ns: int = 0
    """Colour and depth must carry the same stamp (the contract); raise for other bags."""
    tf_tolerance_ns: int = 100_000_000
    """Nearest /tf transform within this of the frame's stamp."""
    stale_ns: int = 2_000_000_000
    """An image whose partner has not come after this much bag time is dropped (and counted)."""


@dataclass
class AssembledFrame:
    """A frame and where it came from: the colour image's header and the pair's log time."""

    frame: RGBDFrame
    color_header: Any  # std_msgs/Header of the colour image
    log_time_ns: int


@dataclass
class FrameAssembler:
    """Feed messages with :meth:`add`; it returns the frames they complete."""

    config: FrameConfig = field(default_factory=FrameConfig)
    skipped: Counter = field(default_factory=Counter)
    """Reason -> images or frames that were dropped."""
    notes: Counter = field(default_factory=Counter)
    """Things worth knowing that did not drop a frame."""

    def __post_init__(self) -> None:
        from workcell.ros.tf_buffer import TfBuffer

        self.tf = TfBuffer(cache_s=30.0)
        self._colour: dict[int, tuple[Any, int]] = {}  # stamp -> (Image, log time)
        self._depth: dict[int, tuple[Any, int]] = {}
        self._info = None

    @property
    def topics(self) -> list[str]:
        c = self.config
        return [c.color_topic, c.depth_topic, c.info_topic, TOPIC_TF, TOPIC_TF_STATIC]

    def preload_static(self, bag: BagReader) -> int:
        """Feed the bag's /tf_static messages ahead of the frames; returns how many.

        Static transforms hold for all time, but a recorder that joins late gets the publisher's
        transient-local /tf_static only on discovery, so it can be logged after the first images
        (seen: a demo bag whose first frame had no world transform). Reading them first is what
        a player does when it latches /tf_static at start. Adding them again later is harmless.
        """
        from rclpy.serialization import deserialize_message
        from tf2_msgs.msg import TFMessage

        from workcell.ros.tf_buffer import TransformError

        if TOPIC_TF_STATIC not in bag.topics:
            return 0
        n = 0
        for m in bag.messages([TOPIC_TF_STATIC]):
            try:
                self.tf.add_message(deserialize_message(m.data, TFMessage), static=True)
                n += 1
            except (TransformError, ValueError, TypeError, RuntimeError):
                self.notes["TF messages with invalid transforms (those ignored)"] += 1
        return n

    def add(self, m: BagMessage) -> list[AssembledFrame]:
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import CameraInfo, Image
        from tf2_msgs.msg import TFMessage

        from workcell.ros.conversions import stamp_to_ns
        from workcell.ros.tf_buffer import TransformError

        c = self.config
        ready: list[int] = []
        try:
            if m.topic in (TOPIC_TF, TOPIC_TF_STATIC):
                try:
                    self.tf.add_message(deserialize_message(m.data, TFMessage), static=m.topic == TOPIC_TF_STATIC)
                except TransformError:
                    self.notes["TF messages with invalid transforms (those ignored)"] += 1
            elif m.topic == c.info_topic:
                self._info = deserialize_message(m.data, CameraInfo)
                ready = sorted(set(self._colour) & set(self._depth))  # pairs that waited for it
            elif m.topic in (c.color_topic, c.depth_topic):
                img = deserialize_message(m.data, Image)
                stamp = stamp_to_ns(img.header.stamp)
                (self._colour if m.topic == c.color_topic else self._depth)[stamp] = (img, m.log_time_ns)
                if stamp in self._colour and stamp in self._depth and self._info is not None:
                    ready = [stamp]
        except (ValueError, TypeError, RuntimeError) as exc:  # rclpy raises these on bad CDR
            self.skipped[f"undecodable {m.topic} message ({type(exc).__name__})"] += 1
        frames = [f for f in (self._assemble(s) for s in ready) if f is not None]
        for pending in (self._colour, self._depth):
            for s in [s for s, (_, lt) in pending.items() if m.log_time_ns - lt > c.stale_ns]:
                del pending[s]
                self.skipped["colour/depth images without a partner of the same stamp"] += 1
        return frames

    def _assemble(self, stamp: int) -> AssembledFrame | None:
        from workcell.ros.conversions import rgbd_from_msgs
        from workcell.ros.tf_buffer import TransformError

        c = self.config
        (c_msg, c_log), (d_msg, d_log) = self._colour.pop(stamp), self._depth.pop(stamp)
        try:
            T = self.tf.lookup(c.world_frame, c_msg.header.frame_id, stamp, c.tf_tolerance_ns)
        except TransformError:
            T = None
            self.notes[NO_WORLD_TF] += 1
        try:
            frame = rgbd_from_msgs(c_msg, d_msg, self._info, T, c.max_stamp_skew_ns)
        except InputError as exc:
            self.skipped[f"rejected input ({exc})"] += 1
            return None
        return AssembledFrame(frame, c_msg.header, max(c_log, d_log))


def iter_rgbd_frames(bag_path: str | os.PathLike[str], config: FrameConfig | None = None) -> Iterator[RGBDFrame]:
    """Every complete RGB-D frame of a bag, in order (BagError on a bad bag or missing topics)."""
    assembler = FrameAssembler(config or FrameConfig())
    with BagReader(bag_path) as bag:
        c = assembler.config
        bag.check_topics([c.color_topic, c.depth_topic, c.info_topic])
        assembler.preload_static(bag)
        wanted = [t for t in assembler.topics if t in bag.topics]
        for m in bag.messages(wanted):
            for f in assembler.add(m):
                yield f.frame
