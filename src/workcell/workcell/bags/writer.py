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

A full disk: every write either writes all of its bytes or raises (ENOSPC, or EFBIG past a
file-size limit); ``end_at_last_chunk()`` then cuts the file back to the end of the last closed
chunk and ends it with a footer (no summary: readers scan the chunks), so the bag up to there
stays readable without a recovery. ``max_bytes`` stops a bag before it grows past a size, with
room kept for the summary (``BagFullError``; the bag is then closed as usual).

Pure Python (mcap + PyYAML): no rclpy.
"""

from __future__ import annotations

import errno
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mcap.writer
import yaml
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, ChunkIndex, DataEnd, Footer, Schema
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
    max_bytes: int = 0
    """Refuse a message (BagFullError) that would take the .mcap file past this size with its summary
    (0: no limit)."""


class BagFullError(BagError):
    """The bag reached its ``max_bytes`` size limit: nothing more is written to it."""


MCAP_MAGIC = b"\x89MCAP0\r\n"


_OP_CHUNK, _OP_MESSAGE_INDEX = 0x06, 0x07


def _chunk_index(writes: list[tuple[int, int, bytes]]) -> ChunkIndex | None:
    """The ChunkIndex of a chunk from the writes that put it on disk (its Chunk record, then its
    MessageIndex records), as mcap's Writer puts it into the summary."""
    chunk = next((w for w in writes if w[2][0] == _OP_CHUNK), None)
    if chunk is None:
        return None
    offset, length, head = chunk
    start, end, uncompressed = struct.unpack_from("<QQQ", head, 9)
    (n,) = struct.unpack_from("<I", head, 37)
    compression = head[41 : 41 + n].decode()
    (compressed,) = struct.unpack_from("<Q", head, 41 + n)
    offsets: dict[int, int] = {}
    index_length = 0
    for w_offset, _length, data in writes:
        pos = 0
        while pos < len(data) and data[pos] == _OP_MESSAGE_INDEX:
            (size,) = struct.unpack_from("<Q", data, pos + 1)
            (channel,) = struct.unpack_from("<H", data, pos + 9)
            offsets[channel] = w_offset + pos
            pos += 9 + size
            index_length += 9 + size
    return ChunkIndex(
        message_start_time=start,
        message_end_time=end,
        chunk_start_offset=offset,
        chunk_length=length,
        message_index_offsets=offsets,
        message_index_length=index_length,
        compression=compression,
        compressed_size=compressed,
        uncompressed_size=uncompressed,
    )


class _WholeWrites:
    """The .mcap output: unbuffered, and ``write`` writes all of its bytes or raises OSError. A short
    write (the disk or the file-size limit reached mid-write) is never taken for a whole one, and no
    buffered bytes are left to land after a failure; ``tell`` counts the bytes really written."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115 (closed in close())
        self._pos = 0
        self.capture: list[tuple[int, int, bytes]] | None = None
        """While a list: (offset, length, bytes) of each write, a chunk record's only up to its data."""

    def write(self, data: bytes | memoryview) -> int:
        view = memoryview(data).cast("B")
        if self.capture is not None and view.nbytes:
            head = view[:64] if view[0] == _OP_CHUNK else view
            self.capture.append((self._pos, view.nbytes, bytes(head)))
        while view.nbytes:
            n = self._f.write(view)
            if not n:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            self._pos += n
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        return self._f.fileno()

    def close(self) -> None:
        self._f.close()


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
        self._schema_bytes = 0
        self._records: dict[str, tuple[Schema, Channel]] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self.bytes_flushed = 0
        """Size of the file up to the end of the last closed chunk."""
        self._flushed_span: tuple[int | None, int | None] = (None, None)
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
            self._stream = _WholeWrites(self.path / self.file_name)
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create bag: {exc.strerror}") from None
        compression = CompressionType.ZSTD if self.config.compression == "zstd" else CompressionType.NONE
        # chunks are closed here (write/maybe_flush), not by the mcap writer's own size check
        self._writer = Writer(
            self._stream, chunk_size=1 << 62, compression=compression, enable_crcs=self.config.chunk_crc
        )
        self._writer.start(profile="ros2", library=LIBRARY)
        self._stream.flush()
        self.bytes_flushed = self._stream.tell()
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
        self._schema_bytes += len(definition.text)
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
        self._records[topic.name] = (
            Schema(
                id=self._schemas[topic.type],
                name=topic.type,
                encoding=definition.encoding,
                data=definition.text.encode("utf-8"),
            ),
            Channel(
                id=self._channels[topic.name],
                topic=topic.name,
                message_encoding=topic.serialization_format,
                metadata=metadata,
                schema_id=self._schemas[topic.type],
            ),
        )

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialised message (bytes as received) to ``topic``."""
        if self._writer is None:
            raise BagError("bag writer is not open")
        channel = self._channels.get(topic)
        if channel is None:
            raise BagError(f"topic {topic!r} was not added to the bag")
        limit = self.config.max_bytes
        if limit and self._stream.tell() + self._open_bytes + len(data) + 64 + self._summary_reserve() > limit:
            raise BagFullError(f"{self.path}: size limit of {limit} bytes reached")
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

    def _summary_reserve(self) -> int:
        """Bytes kept free under ``max_bytes`` for what close() writes: the summary (schemas, channels,
        chunk and message indexes, statistics), the rosbag2 metadata record and the footer."""
        return (
            16384
            + 2 * self._schema_bytes
            + 4096 * len(self._topics)
            + (self.chunks_closed + 1) * (96 + 24 * len(self._topics))
        )

    def _on_chunk_closed(self) -> None:
        self._stream.flush()
        if self.config.fsync:
            os.fsync(self._stream.fileno())
        self.bytes_flushed = self._stream.tell()
        self._flushed_span = (self._start, self._end)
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
        self._stream.capture = []
        try:
            self._writer.flush()  # closes the open chunk (public mcap API) and flushes the stream
        finally:
            writes, self._stream.capture = self._stream.capture, None
        index = _chunk_index(writes)
        if index is not None:
            self._chunk_indexes.append(index)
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

    def end_at_last_chunk(self) -> None:
        """After a failed write (disk full, file-size limit): end the bag at the last closed chunk.

        The file is cut back to ``bytes_flushed`` (which frees the partial chunk) and ended there with
        a summary of the closed chunks (their schemas, channels and chunk indexes: readers that need an
        indexed file open it) and the footer; metadata.yaml lists what the closed chunks hold. The
        messages after the last closed chunk are lost. Raises OSError if even that cannot be written."""
        if self._stream is None:
            return
        self._writer = None
        try:
            self._stream.close()
        except OSError:
            pass
        self._stream = None
        self._counts = {t: n for t, n in self.flushed_counts.items() if n}
        self._topics = {t: info for t, info in self._topics.items() if t in self._counts}
        rb = RecordBuilder()
        DataEnd(data_section_crc=0).write(rb)
        summary_start = self.bytes_flushed + rb.count
        for schema in {self._records[t][0].id: self._records[t][0] for t in self._topics}.values():
            schema.write(rb)
        for t in self._topics:
            self._records[t][1].write(rb)
        for index in self._chunk_indexes:
            index.write(rb)
        Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0).write(rb)
        rb.write(MCAP_MAGIC)
        with open(self.path / self.file_name, "r+b") as f:
            f.truncate(self.bytes_flushed)
            f.seek(self.bytes_flushed)
            f.write(rb.end())
            f.flush()
            if self.config.fsync:
                os.fsync(f.fileno())
        self._start, self._end = self._flushed_span
        self.messages_flushed = self.message_count
        write_metadata_yaml(self.path, self.metadata())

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
