"""The player: publish a bag's messages with their original timing and recorded QoS.

Thin ROS glue: messages come from :class:`workcell.bags.reader.BagReader` as serialised
bytes and are published as they are (``Publisher.publish(bytes)``). Each topic is offered
with the QoS its publishers offered when it was recorded (where they all agreed; reliable
otherwise), or with an override from a YAML file (``topic: {reliability, durability,
history, depth}``, the format of ``ros2 bag play --qos-profile-overrides-path``).

Timing: message k is published at ``t0 + (log_time_k - log_time_first) / rate``; ``rate 0``
publishes as fast as subscribers take them (after each message on a reliable topic the
player waits until every subscriber has acknowledged it). ``clock`` publishes
rosgraph_msgs/Clock with the bag time on /clock (at ``clock_hz`` while waiting, and with
every message), for nodes run with use_sim_time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rclpy.node import Node

from workcell.bags.qos_yaml import adapt_offer, normalise
from workcell.bags.reader import BagReader
from workcell.bags.ros_glue import dict_to_qos, message_class
from workcell.constants import TOPIC_CLOCK
from workcell.errors import BagError, ConfigError


@dataclass
class PlayerConfig:
    """What and how to play."""

    bag: str = ""
    """Bag directory (or .mcap file)."""
    rate: float = 1.0
    """Speed factor; 0 = as fast as subscribers take the messages."""
    loop: bool = False
    """Start again at the end."""
    topics: list[str] = field(default_factory=list)
    """Only these topics (default: all)."""
    start_s: float = 0.0
    """Skip the first ``start_s`` seconds of the bag."""
    clock: bool = False
    """Publish /clock with the bag time."""
    clock_hz: float = 100.0
    """/clock rate while waiting between messages."""
    qos_override_file: str = ""
    """YAML file of per-topic QoS overrides."""
    wait_for_subscribers_s: float = 0.0
    """First wait up to this long until every topic has a subscriber (0: don't wait)."""
    delay_s: float = 0.5
    """Then wait this long (discovery) before the first message."""
    ack_timeout_s: float = 5.0
    """With rate 0: longest wait for subscribers to acknowledge a reliable message."""

    def validate(self) -> None:
        if self.rate < 0:
            raise ConfigError(f"--rate must be >= 0, got {self.rate}")
        if self.start_s < 0:
            raise ConfigError(f"--start must be >= 0, got {self.start_s}")
        if self.clock_hz <= 0:
            raise ConfigError("clock_hz must be > 0")


def load_qos_overrides(path: str) -> dict[str, dict]:
    """Read a ``topic: profile`` YAML file (BagError on a bad file)."""
    p = Path(path)
    if not p.is_file():
        raise BagError(f"{path}: no such QoS override file")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise BagError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise BagError(f"{path}: expected a mapping of topic -> QoS profile")
    return {str(k): normalise(v) for k, v in data.items()}


class PlayerNode(Node):
    """Publishes a bag. ``play()`` runs the playback loop; see the module docstring."""

    def __init__(self, config: PlayerConfig, **kwargs: Any) -> None:
        super().__init__("player", **kwargs)
        config.validate()
        self.config = config
        self.reader = BagReader(config.bag).open()
        topics = self.reader.topics
        self.selected = self.reader.check_topics(config.topics) if config.topics else sorted(topics)
        overrides = load_qos_overrides(config.qos_override_file) if config.qos_override_file else {}
        unknown = set(overrides) - set(topics)
        if unknown:
            raise BagError(f"QoS overrides for topics not in the bag: {', '.join(sorted(unknown))}")
        self.publishers_: dict[str, Any] = {}
        self.reliable: set[str] = set()
        for name in self.selected:
            t = topics[name]
            profile = overrides.get(name) or adapt_offer(t.offered_qos_profiles)
            self.publishers_[name] = self.create_publisher(message_class(t.type), name, dict_to_qos(profile))
            if profile["reliability"] == "reliable":
                self.reliable.add(name)
            self.get_logger().info(f"{name} [{t.type}] {profile['reliability']}/{profile['durability']}")
        self.clock_pub = None
        if config.clock:
            from rosgraph_msgs.msg import Clock

            self._Clock = Clock
            self.clock_pub = self.create_publisher(Clock, TOPIC_CLOCK, 10)
        self.published = dict.fromkeys(self.selected, 0)

    def _publish_clock(self, bag_ns: int) -> None:
        if self.clock_pub is not None:
            msg = self._Clock()
            msg.clock.sec, msg.clock.nanosec = bag_ns // 1_000_000_000, bag_ns % 1_000_000_000
            self.clock_pub.publish(msg)

    def _wait_until(self, target: float, bag_at: Any, next_ns: int) -> None:
        step = 1.0 / self.config.clock_hz
        while True:
            now = time.monotonic()
            if now >= target:
                return
            time.sleep(min(step, target - now))
            if self.clock_pub is not None:
                self._publish_clock(min(bag_at(time.monotonic()), next_ns))  # never ahead of the bag

    def play(self, should_stop: Any = lambda: False) -> dict[str, int]:
        """Play the bag (once, or until stopped with ``loop``). Returns counts per topic."""
        cfg = self.config
        first, _ = self.reader.time_range()
        start_ns = first + int(cfg.start_s * 1e9)
        deadline = time.monotonic() + cfg.wait_for_subscribers_s
        while time.monotonic() < deadline and any(p.get_subscription_count() == 0 for p in self.publishers_.values()):
            time.sleep(0.05)
        time.sleep(cfg.delay_s)  # the subscriber side may match a moment after we see it
        from rclpy.duration import Duration

        ack_timeout = Duration(seconds=cfg.ack_timeout_s)
        while True:
            t0 = time.monotonic()
            for m in self.reader.messages(self.selected, start_ns=start_ns):
                if should_stop():
                    return self.published
                if cfg.rate > 0:
                    target = t0 + (m.log_time_ns - start_ns) * 1e-9 / cfg.rate

                    def bag_at(now: float, _t0: float = t0) -> int:
                        return start_ns + int((now - _t0) * cfg.rate * 1e9)

                    self._wait_until(target, bag_at, m.log_time_ns)
                self._publish_clock(m.log_time_ns)
                pub = self.publishers_[m.topic]
                pub.publish(m.data)
                self.published[m.topic] += 1
                if cfg.rate == 0 and m.topic in self.reliable:
                    pub.wait_for_all_acked(ack_timeout)
            if not cfg.loop:
                return self.published

    def destroy_node(self) -> None:
        self.reader.close()
        super().destroy_node()


def run_player(config: PlayerConfig, args: list[str] | None = None) -> dict[str, int]:
    """init, play, shut down; Ctrl-C / SIGTERM stop playback cleanly. Returns the counts."""
    from workcell.env import apply_ros_environment

    apply_ros_environment()
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    node = None
    counts: dict[str, int] = {}
    try:
        node = PlayerNode(config)
        counts = node.play(should_stop=lambda: not rclpy.ok())
        for name in node.reliable:
            node.publishers_[name].wait_for_all_acked(rclpy.duration.Duration(seconds=2.0))
    except (KeyboardInterrupt, ExternalShutdownException):
        counts = node.published if node is not None else {}
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    print(f"[player] published {sum(counts.values())} messages on {len(counts)} topics", flush=True)
    return counts


def main(argv: list[str] | None = None) -> int:
    """Console script ``player``: parameters from --ros-args (bag, rate, loop, topics, start, clock)."""
    import sys

    from workcell.env import apply_ros_environment

    args = sys.argv if argv is None else argv
    own = args[1 : args.index("--ros-args")] if "--ros-args" in args else args[1:]
    if any(a in ("-h", "--help") for a in own):
        print(f"usage: player --ros-args -p bag:=DIR [-p rate:=1.0 -p loop:=true -p clock:=true ...]\n\n{__doc__}")
        return 0
    apply_ros_environment()
    import rclpy

    rclpy.init(args=args)
    probe = rclpy.create_node("player_params", allow_undeclared_parameters=True,
                              automatically_declare_parameters_from_overrides=True)
    get = probe.get_parameter_or

    def val(name: str, default: Any) -> Any:
        p = get(name, None)
        return default if p is None or p.value is None else p.value

    cfg = PlayerConfig(
        bag=str(val("bag", "")),
        rate=float(val("rate", 1.0)),
        loop=bool(val("loop", False)),
        topics=[t for t in val("topics", []) if t],
        start_s=float(val("start", 0.0)),
        clock=bool(val("clock", False)),
        qos_override_file=str(val("qos_override", "")),
    )
    probe.destroy_node()
    rclpy.try_shutdown()
    try:
        run_player(cfg)
    except (BagError, ConfigError) as exc:
        print(f"[player] error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
