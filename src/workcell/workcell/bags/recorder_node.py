"""The recorder node: subscribe to topics with serialised (raw) callbacks and write a bag.

Thin ROS glue around :class:`workcell.bags.session.RecordingSession` (writer thread +
BagWriter, no rclpy). The node
- discovers topic types and the publishers' offered QoS (``get_publishers_info_by_topic``)
  and requests what matches all of them: reliable only where every publisher offers
  reliable, transient local where every publisher offers it (``/tf_static``); mixed or
  incompatible offers are logged, never silent;
- subscribes with ``raw=True``: the CDR bytes go to the bag as received;
- with ``all``, picks up topics that appear later (checked every ``discovery_period_s``);
- counts received / written / dropped messages and logs them every ``stats_period_s``;
- on SIGINT/SIGTERM stops cleanly: the queue is drained and the bag closed (metadata.yaml);
- on a full disk (or past ``max_bytes``) stops too: the bag ends at its last closed chunk, readable,
  and the node raises RecorderStopped with the reason in one line (``workcell record`` exits 1).

Parameters (ROS): output, topics, all, exclude, zstd, chunk_size, flush_interval,
queue_depth, status_file, max_bytes. ``workcell record`` sets them from its command line.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from workcell.bags.qos_yaml import QosDict, adapt_request
from workcell.bags.ros_glue import dict_to_qos, message_class, qos_to_dict
from workcell.bags.session import RecordingSession
from workcell.bags.writer import BagWriterConfig, TopicInfo
from workcell.errors import BagError, ConfigError

HIDDEN_TOPIC = re.compile(r"(^|/)_")


@dataclass
class RecorderConfig:
    """What and how the recorder records."""

    output: str = ""
    """Bag directory; default ``bags/session_<UTC time>``. Must not exist."""
    topics: list[str] = field(default_factory=list)
    """Topics to record (recorded once they appear). Empty and ``all_topics``: everything."""
    all_topics: bool = False
    """Record every topic, including ones that appear later."""
    exclude: str = ""
    """Regular expression of topics not to record (with ``all_topics``)."""
    zstd: bool = False
    """zstd chunk compression."""
    chunk_size: int = 1024 * 1024
    """MCAP chunk size in bytes (bounds the loss on a crash)."""
    flush_interval_s: float = 0.5
    """Close a chunk at least this often (bounds the loss on a crash, in time)."""
    fsync: bool = False
    """fsync each chunk (survives power loss; costs throughput)."""
    queue_depth: int = 30
    """Subscription history depth (messages kept while the executor is busy)."""
    discovery_period_s: float = 0.5
    """How often to look for new topics and publishers."""
    stats_period_s: float = 5.0
    """How often to log the counts (0: never)."""
    max_queue_bytes: int = 512 * 1024 * 1024
    """Writer queue bound in bytes; beyond it messages are dropped and counted."""
    status_file: str = ""
    """If set, a JSON file with the counts, rewritten after each chunk (tests, benchmarks)."""
    include_hidden: bool = False
    """Also record hidden topics (a path component starting with '_') with ``all_topics``."""
    max_bytes: int = 0
    """Stop once the bag file would grow past this many bytes (0: until the disk is full)."""

    def validate(self) -> None:
        if not self.topics and not self.all_topics:
            raise ConfigError("nothing to record: give topics or --all")
        if self.exclude:
            try:
                re.compile(self.exclude)
            except re.error as exc:
                raise ConfigError(f"invalid --exclude regular expression {self.exclude!r}: {exc}") from None
        if self.chunk_size < 1024:
            raise ConfigError("chunk_size must be at least 1024 bytes")
        if self.flush_interval_s <= 0:
            raise ConfigError("flush_interval must be > 0")
        if self.queue_depth < 1:
            raise ConfigError("queue_depth must be >= 1")
        if self.max_bytes and self.max_bytes < 65536:
            raise ConfigError(f"max_bytes must be 0 (no limit) or at least 65536, got {self.max_bytes}")


class RecorderStopped(BagError):
    """The recorder stopped before it was asked to: the disk is full or the size limit was reached."""


def default_output() -> str:
    return str(Path("bags") / datetime.now(UTC).strftime("session_%Y%m%d_%H%M%S"))


class RecorderNode(Node):
    """Records topics to a rosbag2 MCAP directory. See the module docstring."""

    def __init__(self, config: RecorderConfig | None = None, **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        self.config = self._declare(config or RecorderConfig())
        self.config.validate()
        cfg = self.config
        self.output = cfg.output or default_output()
        self._exclude = re.compile(cfg.exclude) if cfg.exclude else None
        self._subs: dict[str, Any] = {}
        self._known_publishers: dict[str, set[bytes]] = {}
        self._requested: dict[str, QosDict] = {}
        self._warned: set[tuple[str, str]] = set()
        self._skipped: set[str] = set()
        self.session = RecordingSession(
            self.output,
            BagWriterConfig(
                chunk_size=cfg.chunk_size,
                flush_interval_s=cfg.flush_interval_s,
                compression="zstd" if cfg.zstd else "none",
                fsync=cfg.fsync,
                max_bytes=cfg.max_bytes,
            ),
            max_queue_bytes=cfg.max_queue_bytes,
            status_file=cfg.status_file or None,
        ).start()
        self._closed = False
        self.get_logger().info(
            f"recording to {self.output} ({'all topics' if cfg.all_topics else ', '.join(cfg.topics)}"
            f"{', exclude ' + cfg.exclude if cfg.exclude else ''}{', zstd' if cfg.zstd else ''})"
        )
        self._discover()
        self.create_timer(cfg.discovery_period_s, self._discover)
        self.create_timer(0.1, self._check_stopped)
        if cfg.stats_period_s > 0:
            self.create_timer(cfg.stats_period_s, self._log_stats)
        self._t0 = time.monotonic()

    # --- parameters ---------------------------------------------------------------------
    def _declare(self, base: RecorderConfig) -> RecorderConfig:
        def p(name: str, default: Any, text: str, kind: Parameter.Type | None = None) -> Any:
            desc = ParameterDescriptor(description=text)
            if kind is not None:
                return self.declare_parameter(name, Parameter.Type(kind), desc).value
            return self.declare_parameter(name, default, desc).value

        output = p("output", base.output, "bag directory (must not exist); empty: bags/session_<UTC time>")
        topics = self.declare_parameter(
            "topics", list(base.topics) or [""],
            ParameterDescriptor(description="topics to record: a list, or one string separated by spaces/commas",
                                dynamic_typing=True),
        ).value
        if isinstance(topics, str):
            topics = re.split(r"[\s,]+", topics)
        cfg = RecorderConfig(
            output=str(output),
            topics=[str(t) for t in (topics or []) if t],
            all_topics=bool(p("all", base.all_topics, "record every topic, also ones that appear later")),
            exclude=str(p("exclude", base.exclude, "regular expression of topics not to record")),
            zstd=bool(p("zstd", base.zstd, "zstd chunk compression")),
            chunk_size=int(p("chunk_size", base.chunk_size, "MCAP chunk size, bytes")),
            flush_interval_s=float(p("flush_interval", base.flush_interval_s, "close a chunk at least this often, s")),
            fsync=bool(p("fsync", base.fsync, "fsync each chunk")),
            queue_depth=int(p("queue_depth", base.queue_depth, "subscription history depth")),
            stats_period_s=float(p("stats_period", base.stats_period_s, "log counts this often, s (0: never)")),
            status_file=str(p("status_file", base.status_file, "JSON file with the counts, rewritten per chunk")),
            max_bytes=int(p("max_bytes", base.max_bytes, "stop once the bag file would pass this size (0: no limit)")),
            discovery_period_s=base.discovery_period_s,
            max_queue_bytes=base.max_queue_bytes,
            include_hidden=base.include_hidden,
        )
        self.add_on_set_parameters_callback(self._on_set)
        return cfg

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        names = ", ".join(p.name for p in params)
        return SetParametersResult(successful=False, reason=f"recorder parameters are fixed at start ({names})")

    # --- discovery ----------------------------------------------------------------------
    def _wanted(self, topic: str) -> bool:
        cfg = self.config
        if topic in cfg.topics:
            return True
        if not cfg.all_topics:
            return False
        if not cfg.include_hidden and HIDDEN_TOPIC.search(topic):
            return False
        return not (self._exclude and self._exclude.search(topic))

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs:
                self._check_new_publishers(topic)
                continue
            if topic in self._skipped or not self._wanted(topic):
                continue
            if len(types) != 1:
                self._warn_once(topic, "types", f"{topic}: several types {types}: not recorded")
                continue
            infos = [i for i in self.get_publishers_info_by_topic(topic) if i.node_name != self.get_name()]
            if not infos:
                continue
            self._subscribe(topic, types[0], infos)

    def _subscribe(self, topic: str, type_name: str, infos: list[Any]) -> None:
        try:
            msg_type = message_class(type_name)
        except BagError as exc:
            self._skipped.add(topic)
            self.get_logger().error(str(exc))
            return
        offers = [qos_to_dict(i.qos_profile) for i in infos]
        request, warnings = adapt_request(offers, self.config.queue_depth)
        for w in warnings:
            self.get_logger().warning(f"{topic}: {w}")
        type_hash = str(getattr(infos[0], "topic_type_hash", "") or "")
        if not type_hash.startswith("RIHS01_"):
            type_hash = ""  # the writer then takes it from the installed type description
        self.session.add_topic(TopicInfo(topic, type_name, offers, type_description_hash=type_hash))

        def callback(data: bytes, info: dict, _topic: str = topic) -> None:
            recv = int(info.get("received_timestamp", 0)) or time.time_ns()
            sent = int(info.get("source_timestamp", 0)) or recv
            self.session.submit(_topic, data, recv, sent)

        self._subs[topic] = self.create_subscription(msg_type, topic, callback, dict_to_qos(request), raw=True)
        self._requested[topic] = request
        self._known_publishers[topic] = {bytes(i.endpoint_gid) for i in infos}
        self.get_logger().info(
            f"recording {topic} [{type_name}] {request['reliability']}/{request['durability']}"
            f" (offered by {len(infos)} publisher(s))"
        )

    def _check_new_publishers(self, topic: str) -> None:
        """Log publishers that joined later with a QoS our subscription cannot match."""
        request = self._requested[topic]
        known = self._known_publishers.setdefault(topic, set())
        for info in self.get_publishers_info_by_topic(topic):
            gid = bytes(info.endpoint_gid)
            if gid in known or info.node_name == self.get_name():
                continue
            known.add(gid)
            offer = qos_to_dict(info.qos_profile)
            if request["reliability"] == "reliable" and offer["reliability"] != "reliable":
                self.get_logger().warning(
                    f"{topic}: new publisher {info.node_name} offers best effort but the recorder subscribed "
                    "reliable: its messages are NOT recorded"
                )
            elif request["durability"] == "transient_local" and offer["durability"] != "transient_local":
                self.get_logger().warning(
                    f"{topic}: new publisher {info.node_name} offers volatile but the recorder subscribed "
                    "transient local: its messages are NOT recorded"
                )

    def _warn_once(self, topic: str, key: str, text: str) -> None:
        if (topic, key) not in self._warned:
            self._warned.add((topic, key))
            self.get_logger().warning(text)

    def _check_stopped(self) -> None:
        if self.session.stopped.is_set():
            self.get_logger().error(f"recording stopped: {self.session.stop_reason}")
            raise RecorderStopped(f"recording stopped: {self.session.stop_reason}")

    def _log_stats(self) -> None:
        if self.session.error is not None:
            self._warn_once("", "writer", f"the bag writer stopped: {self.session.error} (messages are dropped)")
        s = self.session.stats.as_dict()
        self.get_logger().info(
            f"{len(self._subs)} topics, received {s['received_total']}, written {s['written_total']}, "
            f"dropped {s['dropped_total']}, {s['bytes_written'] / 1e6:.1f} MB"
        )

    # --- shutdown -----------------------------------------------------------------------
    def finish(self) -> dict:
        """Drain the queue and close the bag; returns the final counts."""
        if not self._closed:
            self._closed = True
            for sub in self._subs.values():
                try:
                    self.destroy_subscription(sub)
                except Exception:  # noqa: BLE001 - the context may already be shut down
                    pass
            self._subs.clear()
            self.session.close()
        return self.session.stats.as_dict()

    def destroy_node(self) -> None:
        stats = self.finish()
        print(
            f"[recorder] closed {self.output}: received {stats['received_total']}, written {stats['written_total']}, "
            f"dropped {stats['dropped_total']}",
            flush=True,
        )
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """Console script ``recorder``: parameters from --ros-args (see the module docstring)."""
    import sys

    from workcell.ros.runner import spin_node

    args = sys.argv if argv is None else argv
    if _wants_help(args):
        print(f"usage: recorder --ros-args -p output:=DIR -p all:=true [-p topics:=...] ...\n\n{__doc__}")
        return 0
    return spin_node(RecorderNode, args)


def _wants_help(argv: list[str]) -> bool:
    own = argv[1 : argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    return any(a in ("-h", "--help") for a in own)


if __name__ == "__main__":
    raise SystemExit(main())
