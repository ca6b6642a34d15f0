"""Write a rosbag2 directory with MCAP storage: ``<dir>/<name>_0.mcap`` + ``metadata.yaml``.

What rosbag2 (Jazzy, metadata version 9) writes, so that ``ros2 bag info``, rosbags, the
``mcap`` library and Foxglove read our bags:
- MCAP header profile ``ros2``; one schema per type (encoding ``ros2msg``, the full .msg
  text with dependencies); one channel per topic, message encoding ``cdr``, channel
  metadata ``offered_qos_profiles`` (YAML) and ``topic_type_hash``;
- messages are the serialised CDR bytes exactly as received (no round trip);
- on close: a ``rosbag2`` metadata record holding ``serialized_metadata`` and the
  ``metadata.yaml`` file (written last, atomically: a bag without it was not closed).

Crash safety: data goes to disk in chunks. A chunk is closed when it exceeds
``chunk_size`` bytes *or* when ``flush_interval_s`` has passed since the last close
(``maybe_flush``, called by the writer thread even when no message arrives), so a
killed writer loses at most the messages of the last ``flush_interval_s`` seconds or
the last ``chunk_size`` bytes, whichever is reached first. ``workcell bag recover`` rebuilds
the bag from the chunks that made it to disk. ``fsync`` also pushes each closed chunk
through the OS cache (power loss), at some cost in throughput.

Pure Python (mcap + PyYAML): no rclpy.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mcap.writer
import yaml
import zstandard
from mcap.writer import CompressionType, Writer

from workcell.bags.msgdefs import MessageDefinition, message_definition, type_hash
from workcell.bags.qos_yaml import QosDict, dump_profiles, normalise
from workcell.errors import BagError

ZSTD_LEVEL = 1
"""zstd level of chunk compression. mcap's Writer calls ``zstandard.compress`` (level 3):
on noisy 640x480 RGB-D that is ~25 MB/s on this 2-core machine, slower than the 46 MB/s
the camera produces; level 1 compresses ~85 MB/s for a ratio of 0.44 instead of 0.40
(rosbag2's ``zstd_fast`` preset makes the same trade)."""


class _LevelledZstd:
    """Stands in for the ``zstandard`` module inside ``mcap.writer`` to set the level."""

    ZstdError = zstandard.ZstdError

    @staticmethod
    def compress(data: bytes) -> bytes:
        return zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(data)  # one per call: thread safe


if getattr(mcap.writer, "zstandard", None) is zstandard:
    mcap.writer.zstandard = _LevelledZstd  # type: ignore[assignment]

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9  # what rosbag2 in Jazzy writes
ROS_DISTRO = "jazzy"
LIBRARY = "workcell-bags (mcap-python)"


@dataclass
class BagWriterConfig:
    """How a bag is written."""

    chunk_size: int = 1024 * 1024
    """Close a chunk once it holds more than this many bytes (MCAP chunk size)."""
    flush_interval_s: float = 0.5
    """Close the open chunk at least this often (bounds the loss when the writer is killed)."""
    compression: str = "none"
    """Chunk compression: 'none' or 'zstd'."""
    fsync: bool = False
    """fsync the file after each closed chunk (survives power loss, costs throughput)."""
    chunk_crc: bool = False
    """CRC32 of every chunk (off by default, as in rosbag2: ~20% of the writer's CPU at 46 MB/s).
    Truncation is detected without it; with it, recovery also stops at a corrupted chunk."""
    overwrite: bool = False
    """Replace an existing bag directory instead of refusing."""


@dataclass
class TopicInfo:
    """One topic of a bag (rosbag2 TopicMetadata)."""

    name: str
    type: str  # pkg/msg/Type
    offered_qos_profiles: list[QosDict] = field(default_factory=list)
    serialization_format: str = "cdr"
    type_description_hash: str = ""
    definition: MessageDefinition | None = None  # looked up from the ament index when None
    extra_metadata: dict[str, str] = field(default_factory=dict)


class BagWriter:
    """Context manager writing a rosbag2 MCAP directory.

    >>> with BagWriter("out_dir") as bag:
    ...     bag.add_topic(TopicInfo("/chatter", "std_msgs/msg/String"))
    ...     bag.write("/chatter", cdr_bytes, log_time_ns)
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        config: BagWriterConfig | None = None,
        file_name: str | None = None,
        into_existing: bool = False,
    ) -> None:
        """``file_name``: the .mcap name (default ``<dir>_0.mcap``); ``into_existing``: write
        into an existing directory that holds no metadata.yaml and no file of that name
        (used by recovery in place)."""
        self.path = Path(path)
        self._into_existing = into_existing
        self.config = config or BagWriterConfig()
        if self.config.compression not in ("none", "zstd"):
            raise BagError(f"unknown compression {self.config.compression!r} (none, zstd)")
        self._writer: Writer | None = None
        self._stream: Any = None
        self._topics: dict[str, TopicInfo] = {}
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._last_flush = time.monotonic()
        self._unflushed = 0
        self._open_bytes = 0
        self.messages_flushed = 0
        """Messages in closed chunks (on disk): what a crash cannot take away."""
        self.flushed_counts: dict[str, int] = {}
        self.chunks_closed = 0
        """The same, per topic."""
        self.file_name = file_name or f"{self.path.name}_0.mcap"

    # --- lifecycle -------------------------------------------------------------------
    def open(self) -> BagWriter:
        if self._into_existing and self.path.is_dir():
            if (self.path / METADATA_FILE).exists() or (self.path / self.file_name).exists():
                raise BagError(f"{self.path}: already holds a bag")
        elif self.path.exists():
            if not self.config.overwrite:
                raise BagError(f"{self.path}: already exists (choose another output or pass --overwrite)")
            if self.path.is_dir():
                for child in self.path.iterdir():
                    if child.is_file():
                        child.unlink()
            else:
                self.path.unlink()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.path / self.file_name, "wb")  # noqa: SIM115 (closed in close())
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create bag: {exc.strerror}") from None
        compression = CompressionType.ZSTD if self.config.compression == "zstd" else CompressionType.NONE
        # chunks are closed here (write/maybe_flush), not by the mcap writer's own size check
        self._writer = Writer(
            self._stream, chunk_size=1 << 62, compression=compression, enable_crcs=self.config.chunk_crc
        )
        self._writer.start(profile="ros2", library=LIBRARY)
        self._stream.flush()
        return self

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def topics(self) -> dict[str, TopicInfo]:
        return dict(self._topics)

    @property
    def counts(self) -> dict[str, int]:
        return dict(self._counts)

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    # --- writing ---------------------------------------------------------------------
    def add_topic(self, topic: TopicInfo) -> None:
        """Declare a topic (schema + channel). Adding the same topic twice is a no-op."""
        if self._writer is None:
            raise BagError("bag writer is not open")
        if topic.name in self._channels:
            return
        topic.offered_qos_profiles = [normalise(p) for p in topic.offered_qos_profiles]
        if not topic.type_description_hash:
            topic.type_description_hash = type_hash(topic.type)
        definition = topic.definition or message_definition(topic.type)
        if topic.type not in self._schemas:
            self._schemas[topic.type] = self._writer.register_schema(
                name=topic.type, encoding=definition.encoding, data=definition.text.encode("utf-8")
            )
        metadata = {
            "offered_qos_profiles": dump_profiles(topic.offered_qos_profiles),
            "topic_type_hash": topic.type_description_hash,
            **topic.extra_metadata,
        }
        self._channels[topic.name] = self._writer.register_channel(
            topic=topic.name,
            message_encoding=topic.serialization_format,
            schema_id=self._schemas[topic.type],
            metadata=metadata,
        )
        self._topics[topic.name] = topic
        self._counts[topic.name] = 0

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialised message (bytes as received) to ``topic``."""
        if self._writer is None:
            raise BagError("bag writer is not open")
        channel = self._channels.get(topic)
        if channel is None:
            raise BagError(f"topic {topic!r} was not added to the bag")
        self._writer.add_message(
            channel_id=channel,
            log_time=int(log_time_ns),
            data=data,
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
            sequence=self._counts[topic],
        )
        self._counts[topic] += 1
        self._unflushed += 1
        t = int(log_time_ns)
        self._start = t if self._start is None else min(self._start, t)
        self._end = t if self._end is None else max(self._end, t)
        self._open_bytes += len(data) + 31  # message record overhead
        if self._open_bytes > self.config.chunk_size:
            self.flush()

    def _on_chunk_closed(self) -> None:
        self._stream.flush()
        if self.config.fsync:
            os.fsync(self._stream.fileno())
        self.messages_flushed = self.message_count
        self.flushed_counts = dict(self._counts)
        self.chunks_closed += 1
        self._unflushed = 0
        self._open_bytes = 0
        self._last_flush = time.monotonic()

    def flush(self) -> None:
        """Close the open chunk and push it to the OS (and to disk with ``fsync``)."""
        if self._writer is None or not self._unflushed:
            return
        self._writer.flush()  # closes the open chunk (public mcap API) and flushes the stream
        self._on_chunk_closed()

    def maybe_flush(self) -> bool:
        """Flush when ``flush_interval_s`` has passed since the last chunk closed."""
        if self._unflushed and time.monotonic() - self._last_flush >= self.config.flush_interval_s:
            self.flush()
            return True
        return False

    # --- closing ---------------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """The rosbag2_bagfile_information mapping of metadata.yaml (version 9)."""
        start = self._start or 0
        duration = max(0, (self._end or 0) - start)
        count = self.message_count
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type,
                        "serialization_format": t.serialization_format,
                        "offered_qos_profiles": t.offered_qos_profiles,
                        "type_description_hash": t.type_description_hash,
                    },
                    "message_count": self._counts[t.name],
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [
                {
                    "path": self.file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": {},
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> None:
        """Finish the MCAP file (summary, indexes) and write metadata.yaml."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        try:
            info = self.metadata()
            text = yaml.safe_dump(info, default_flow_style=False, sort_keys=False)
            writer.add_metadata("rosbag2", {"serialized_metadata": text})
            writer.finish()
            self._stream.flush()
            if self.config.fsync:
                os.fsync(self._stream.fileno())
        finally:
            self._stream.close()
        self.messages_flushed = self.message_count
        self.flushed_counts = dict(self._counts)
        write_metadata_yaml(self.path, info)


def write_metadata_yaml(path: Path, info: dict[str, Any]) -> None:
    """Write ``metadata.yaml`` atomically (a reader never sees half a file)."""
    tmp = path / (METADATA_FILE + ".tmp")
    tmp.write_text(
        yaml.safe_dump({"rosbag2_bagfile_information": info}, default_flow_style=False, sort_keys=False),
        encoding="utf-8",
    )
    tmp.replace(path / METADATA_FILE)
