"""Read a rosbag2 directory with MCAP storage (ours, ``ros2 bag record``'s, rosbags').

Every problem with the input becomes a :class:`workcell.errors.BagError` naming the path
and the cause: a missing directory, a directory that is not a bag, a bag that was never
closed (its recorder was killed: recover it first), a truncated or corrupt file, an
unknown topic. Pure Python (mcap + PyYAML): no rclpy.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader

from workcell.bags.qos_yaml import QosDict, load_profiles
from workcell.bags.writer import METADATA_FILE
from workcell.errors import BagError


@dataclass
class BagTopic:
    """One topic of a bag as read back: its metadata, QoS and schema."""

    name: str
    type: str
    message_count: int
    offered_qos_profiles: list[QosDict] = field(default_factory=list)
    serialization_format: str = "cdr"
    type_description_hash: str = ""
    schema_encoding: str = ""
    schema_text: str = ""


@dataclass(frozen=True)
class BagMessage:
    """One serialised message: ``data`` is the CDR bytes exactly as recorded."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def _recover_hint(path: Path) -> str:
    return f"run `workcell bag recover {path}` to rebuild it"


class BagReader:
    """Context manager reading a rosbag2 MCAP bag directory (or a single ``.mcap`` file)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.metadata: dict[str, Any] = {}
        self._files: list[Path] = []
        self._streams: list[IO[bytes]] = []
        self._readers: list[McapReader] = []
        self._topics: dict[str, BagTopic] = {}

    # --- opening ---------------------------------------------------------------------
    def open(self) -> BagReader:
        path = self.path
        if not path.exists():
            raise BagError(f"{path}: no such bag directory")
        if path.is_file():
            if path.suffix != ".mcap":
                raise BagError(f"{path}: not a bag (expected a rosbag2 directory or an .mcap file)")
            self._files = [path]
        else:
            meta = path / METADATA_FILE
            mcaps = sorted(path.glob("*.mcap"))
            if not meta.is_file():
                if mcaps:
                    raise BagError(f"{path}: bag was not closed (no {METADATA_FILE}; the recorder was killed?): "
                                   + _recover_hint(path))
                if any(path.glob("*.db3")):
                    raise BagError(f"{path}: sqlite3 bags are not supported (record with MCAP storage)")
                raise BagError(f"{path}: not a bag (no {METADATA_FILE} and no .mcap file)")
            self.metadata = self._load_metadata(meta)
            storage = self.metadata.get("storage_identifier", "")
            if storage != "mcap":
                raise BagError(f"{path}: storage {storage!r} is not supported (only mcap)")
            if self.metadata.get("compression_mode"):
                raise BagError(f"{path}: file-compressed bags are not supported (use MCAP chunk compression)")
            names = self.metadata.get("relative_file_paths") or []
            self._files = [path / n for n in names]
            missing = [str(f) for f in self._files if not f.is_file()]
            if missing or not self._files:
                raise BagError(f"{path}: bag file(s) missing: {', '.join(missing) or 'none listed'}")
        try:
            for f in self._files:
                stream = open(f, "rb")  # noqa: SIM115 (closed in close())
                self._streams.append(stream)
                self._check_complete(f, stream)
                reader = make_reader(stream)
                self._readers.append(reader)
            self._topics = self._collect_topics()
        except BagError:
            self.close()
            raise
        except (McapError, OSError, ValueError, KeyError, EOFError) as exc:
            self.close()
            raise BagError(f"{path}: unreadable bag file ({type(exc).__name__}: {exc}); " + _recover_hint(path)) from None
        return self

    @staticmethod
    def _load_metadata(meta: Path) -> dict[str, Any]:
        try:
            data = yaml.safe_load(meta.read_text(encoding="utf-8"))
            info = data["rosbag2_bagfile_information"]
            if not isinstance(info, dict):
                raise TypeError("not a mapping")
            return info
        except (yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError) as exc:
            raise BagError(f"{meta}: not a rosbag2 metadata file ({exc})") from None

    @staticmethod
    def _check_complete(path: Path, stream: IO[bytes]) -> None:
        magic = b"\x89MCAP0\r\n"
        head = stream.read(8)
        if head != magic:
            raise BagError(f"{path}: not an MCAP file")
        stream.seek(0, os.SEEK_END)
        size = stream.tell()
        if size < 8 + 8 + 29:
            raise BagError(f"{path}: truncated MCAP file ({size} bytes); " + _recover_hint(path.parent))
        stream.seek(-8, os.SEEK_END)
        if stream.read(8) != magic:
            raise BagError(f"{path}: truncated MCAP file (no end magic); " + _recover_hint(path.parent))
        stream.seek(0)

    def _collect_topics(self) -> dict[str, BagTopic]:
        topics: dict[str, BagTopic] = {}
        for reader in self._readers:
            summary = reader.get_summary()
            if summary is None:
                raise BagError(f"{self.path}: MCAP file has no summary; " + _recover_hint(self.path))
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            for cid, ch in summary.channels.items():
                schema = summary.schemas.get(ch.schema_id)
                prev = topics.get(ch.topic)
                n = counts.get(cid, 0) + (prev.message_count if prev else 0)
                topics[ch.topic] = BagTopic(
                    name=ch.topic,
                    type=schema.name if schema else "",
                    message_count=n,
                    offered_qos_profiles=load_profiles(ch.metadata.get("offered_qos_profiles", "")),
                    serialization_format=ch.message_encoding,
                    type_description_hash=ch.metadata.get("topic_type_hash", ""),
                    schema_encoding=schema.encoding if schema else "",
                    schema_text=schema.data.decode("utf-8", "replace") if schema else "",
                )
        # topics declared in metadata.yaml without any message still belong to the bag
        for entry in self.metadata.get("topics_with_message_count", []) or []:
            tm = entry.get("topic_metadata", {})
            name = tm.get("name")
            if name and name not in topics:
                topics[name] = BagTopic(
                    name=name,
                    type=tm.get("type", ""),
                    message_count=int(entry.get("message_count", 0)),
                    offered_qos_profiles=load_profiles(tm.get("offered_qos_profiles")),
                    serialization_format=tm.get("serialization_format", "cdr"),
                    type_description_hash=tm.get("type_description_hash", ""),
                )
        return topics

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for s in self._streams:
            s.close()
        self._streams.clear()
        self._readers.clear()

    # --- queries ---------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, BagTopic]:
        return dict(self._topics)

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self._topics.values())

    def check_topics(self, names: Iterable[str]) -> list[str]:
        """Raise BagError naming any topic the bag does not hold; return the names."""
        names = list(names)
        unknown = [n for n in names if n not in self._topics]
        if unknown:
            known = ", ".join(sorted(self._topics)) or "none"
            raise BagError(f"{self.path}: unknown topic(s) {', '.join(unknown)}; the bag has: {known}")
        return names

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[BagMessage]:
        """Messages in log-time order (across files), optionally of some topics only."""
        selected = None if topics is None else self.check_topics(topics)

        def one(reader: McapReader) -> Iterator[tuple[int, int, BagMessage]]:
            for i, (_, channel, msg) in enumerate(
                reader.iter_messages(topics=selected, start_time=start_ns, end_time=end_ns, log_time_order=True)
            ):
                yield (
                    msg.log_time,
                    i,
                    BagMessage(channel.topic, msg.log_time, msg.publish_time, bytes(msg.data)),
                )

        try:
            if len(self._readers) == 1:
                for _, _, m in one(self._readers[0]):
                    yield m
            else:
                for _, _, m in heapq.merge(*(one(r) for r in self._readers), key=lambda x: (x[0], x[1])):
                    yield m
        except (McapError, OSError, ValueError, KeyError, EOFError) as exc:
            raise BagError(f"{self.path}: corrupt bag file ({type(exc).__name__}: {exc})") from None

    def time_range(self) -> tuple[int, int]:
        """(first, last) log time in ns over all files."""
        starts, ends = [], []
        for reader in self._readers:
            summary = reader.get_summary()
            if summary and summary.statistics and summary.statistics.message_count:
                starts.append(summary.statistics.message_start_time)
                ends.append(summary.statistics.message_end_time)
        return (min(starts), max(ends)) if starts else (0, 0)
