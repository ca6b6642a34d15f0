"""Rebuild a valid bag from one whose writer was killed (SIGKILL, power loss, full disk).

A killed recorder leaves an MCAP file without summary, footer or end magic, and no
``metadata.yaml``: no standard reader opens it. Recovery scans the file record by record
with mcap's ``StreamReader`` (chunk CRCs checked) and keeps every schema, channel and
message up to the first incomplete or corrupt record — i.e. everything in the chunks
that reached the disk — then writes a new, complete MCAP file and ``metadata.yaml``
(channel QoS and type hashes preserved). What is lost is the chunk that was being written
(see BagWriterConfig: at most ``flush_interval_s`` seconds or ``chunk_size`` bytes).

In place (default) the damaged file is kept beside the new one as ``<name>.mcap.damaged``.
Pure Python: no rclpy.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from workcell.bags.msgdefs import MessageDefinition
from workcell.bags.qos_yaml import load_profiles
from workcell.bags.writer import METADATA_FILE, BagWriter, BagWriterConfig, TopicInfo
from workcell.errors import BagError

DAMAGED_SUFFIX = ".damaged"


@dataclass
class RecoverReport:
    """What a recovery kept and why it stopped."""

    source: Path
    output: Path
    messages: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    bytes_total: int = 0
    bytes_recovered: int = 0
    """Offset of the end of the last complete record: what follows is the lost tail."""
    stop_reason: str = ""

    def summary(self) -> str:
        lost = self.bytes_total - self.bytes_recovered
        return (
            f"recovered {self.messages} messages on {len(self.counts)} topics into {self.output} "
            f"({lost} trailing bytes dropped: {self.stop_reason})"
        )


def _find_mcap(path: Path) -> Path:
    if not path.exists():
        raise BagError(f"{path}: no such bag directory")
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagError(f"{path}: not a bag (expected a directory or an .mcap file)")
        return path
    mcaps = sorted(path.glob("*.mcap"))
    if not mcaps:
        raise BagError(f"{path}: not a bag (no .mcap file to recover)")
    if len(mcaps) > 1:
        raise BagError(f"{path}: {len(mcaps)} .mcap files; recover one at a time (pass the file)")
    return mcaps[0]


def is_complete(mcap: Path) -> bool:
    """True if the file ends with the MCAP magic (it was closed)."""
    try:
        with open(mcap, "rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() < 16:
                return False
            f.seek(-8, os.SEEK_END)
            return f.read(8) == b"\x89MCAP0\r\n"
    except OSError:
        return False


def recover(
    src: str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    force: bool = False,
    config: BagWriterConfig | None = None,
) -> RecoverReport:
    """Recover the bag at ``src`` into ``out`` (default: in place). Returns the report."""
    src = Path(src)
    mcap = _find_mcap(src)
    bag_dir = mcap.parent
    if is_complete(mcap) and (bag_dir / METADATA_FILE).exists() and not force:
        raise BagError(f"{src}: bag is complete, nothing to recover (pass --force to rewrite it)")
    in_place = out is None
    if in_place:
        damaged = mcap.with_name(mcap.name + DAMAGED_SUFFIX)
        if damaged.exists():
            raise BagError(f"{damaged} already exists: move it away first")
        os.replace(mcap, damaged)
        (bag_dir / METADATA_FILE).unlink(missing_ok=True)
        source, output, name = damaged, bag_dir, mcap.name
    else:
        source, output, name = mcap, Path(out), None
    report = RecoverReport(source=source, output=output, bytes_total=source.stat().st_size)
    cfg = config or BagWriterConfig(flush_interval_s=1e9, chunk_size=4 * 1024 * 1024)
    try:
        with open(source, "rb") as f, BagWriter(output, cfg, file_name=name, into_existing=in_place) as bag:
            _copy_records(f, bag, report)
    except BagError:
        if in_place:  # put the damaged file back where it was
            (bag_dir / name).unlink(missing_ok=True)
            os.replace(source, bag_dir / name)
        raise
    return report


def _copy_records(f, bag: BagWriter, report: RecoverReport) -> None:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    reader = StreamReader(f, skip_magic=False, validate_crcs=True)
    records = reader.records
    report.stop_reason = "end of file"
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except (McapError, EOFError, struct.error, zlib.error, ValueError, KeyError, IndexError) as exc:
            report.stop_reason = f"incomplete or corrupt record ({type(exc).__name__})"
            break
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message):
            ch = channels.get(record.channel_id)
            if ch is None:
                continue  # its channel record was lost: cannot be decoded
            if ch.topic not in bag.topics:
                bag.add_topic(_topic_info(ch, schemas))
            bag.write(ch.topic, bytes(record.data), record.log_time, record.publish_time)
            report.messages += 1
            report.counts[ch.topic] = report.counts.get(ch.topic, 0) + 1
        # bytes consumed so far: everything up to here was complete
        try:
            report.bytes_recovered = f.tell()
        except OSError:
            pass
    # channels that carried no surviving message still belong to the bag
    for ch in channels.values():
        if ch.topic not in bag.topics:
            bag.add_topic(_topic_info(ch, schemas))


def _topic_info(ch: Channel, schemas: dict[int, Schema]) -> TopicInfo:
    schema = schemas.get(ch.schema_id)
    meta = dict(ch.metadata)
    return TopicInfo(
        name=ch.topic,
        type=schema.name if schema else "",
        offered_qos_profiles=load_profiles(meta.pop("offered_qos_profiles", "")),
        serialization_format=ch.message_encoding,
        type_description_hash=meta.pop("topic_type_hash", ""),
        definition=MessageDefinition(
            schema.name if schema else "",
            schema.encoding if schema else "",
            schema.data.decode("utf-8", "replace") if schema else "",
        ),
        extra_metadata=meta,
    )
