"""Look at live topics (the wheels carry no ros2cli): list, info, hz, echo.

    workcell topic list [-t]                     topics seen on this ROS_DOMAIN_ID (with types)
    workcell topic info /camera/camera/color/image_raw   publishers/subscribers and their QoS
    workcell topic hz /camera/camera/color/image_raw     receive rate, every second
    workcell topic echo /perception/objects --once       one message as YAML-like text

The command joins the graph as a hidden node with the workcell ROS environment, waits
up to ``--wait`` seconds for discovery, and for hz/echo subscribes with a QoS that every
publisher of the topic offers (best effort if any publisher is best effort; transient
local only if all are). Large arrays are shortened in echo (``--full`` prints them).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from typing import Any

from workcell.errors import ConfigError, InputError

ARRAY_PREVIEW = 8


def message_class(type_name: str) -> type:
    """'sensor_msgs/msg/Image' -> the Python message class (InputError if not importable)."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise InputError(f"message type {type_name!r} is not of the form pkg/msg/Type")
    pkg, kind, name = parts
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError):
        raise InputError(f"message type {type_name} is not installed in this environment") from None


def message_to_text(msg: Any, full: bool = False, indent: int = 0) -> str:
    """A YAML-like rendering of a message; sequences longer than 8 are shortened unless ``full``."""
    pad = "  " * indent
    lines = []
    for field in msg.get_fields_and_field_types():
        value = getattr(msg, field)
        if hasattr(value, "get_fields_and_field_types"):
            lines.append(f"{pad}{field}:")
            lines.append(message_to_text(value, full, indent + 1))
            continue
        try:
            seq = list(value) if not isinstance(value, (str, bytes)) and hasattr(value, "__len__") else None
        except TypeError:
            seq = None
        if seq is not None:
            if seq and hasattr(seq[0], "get_fields_and_field_types"):
                lines.append(f"{pad}{field}:  # {len(seq)} item(s)")
                for item in seq if full else seq[:ARRAY_PREVIEW]:
                    body = message_to_text(item, full, indent + 1)
                    lines.append(pad + "- " + body[len(pad) + 2:])
                if not full and len(seq) > ARRAY_PREVIEW:
                    lines.append(f"{pad}- ...  # {len(seq) - ARRAY_PREVIEW} more")
            else:
                shown = seq if full else seq[:ARRAY_PREVIEW]
                more = "" if full or len(seq) <= ARRAY_PREVIEW else f", ...]  # {len(seq)} values"
                text = "[" + ", ".join(repr(v) if isinstance(v, str) else str(v) for v in shown)
                lines.append(f"{pad}{field}: {text}{more or ']'}")
        else:
            lines.append(f"{pad}{field}: {value!r}" if isinstance(value, str) else f"{pad}{field}: {value}")
    return "\n".join(lines)


def _node(wait_s: float, topic: str | None = None):  # noqa: ANN202
    """Join the graph; wait ``wait_s`` for discovery (less once ``topic`` has a publisher)."""
    from workcell.env import apply_ros_environment

    apply_ros_environment()
    import rclpy

    rclpy.init(args=[sys.argv[0]])
    node = rclpy.create_node(f"_workcell_topic_{int(time.time() * 1000) % 100000}")
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if topic is not None and node.count_publishers(topic) > 0:
            time.sleep(0.2)  # let the other endpoints of the topic arrive too
            rclpy.spin_once(node, timeout_sec=0.05)
            break
    return rclpy, node


def _types_of(node, topic: str) -> list[str]:  # noqa: ANN001
    for name, types in node.get_topic_names_and_types():
        if name == topic:
            return list(types)
    return []


def _subscription_qos(node, topic: str):  # noqa: ANN001, ANN202
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from workcell.ros.qos import reliable_qos

    qos = reliable_qos(10)
    infos = node.get_publishers_info_by_topic(topic)
    if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    if infos and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


def _resolve_topic(node, topic: str) -> str:  # noqa: ANN001
    types = _types_of(node, topic)
    if not types:
        known = sorted(n for n, _ in node.get_topic_names_and_types())
        raise ConfigError(f"no topic {topic} on ROS_DOMAIN_ID (seen: {', '.join(known) or 'none'}; try a longer --wait)")
    return types[0]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("verb", choices=("list", "info", "hz", "echo"))
    parser.add_argument("topic", nargs="?", help="topic name (info, hz, echo)")
    parser.add_argument("-t", "--show-types", action="store_true", help="list: also show the message types")
    parser.add_argument("--wait", type=float, default=3.0,
                        help="seconds to wait for discovery (default 3; info/hz/echo stop waiting once the topic is seen)")
    parser.add_argument("--duration", type=float, default=0.0, help="hz/echo: stop after this many seconds (0 = Ctrl-C)")
    parser.add_argument("--once", action="store_true", help="echo: print one message and exit")
    parser.add_argument("--full", action="store_true", help="echo: print whole arrays")


def run(args: argparse.Namespace) -> int:
    if args.verb != "list" and not args.topic:
        raise ConfigError(f"`workcell topic {args.verb}` needs a topic name")
    rclpy, node = _node(args.wait, None if args.verb == "list" else args.topic)
    try:
        if args.verb == "list":
            for name, types in sorted(node.get_topic_names_and_types()):
                print(f"{name} [{', '.join(types)}]" if args.show_types else name)
            return 0
        type_name = _resolve_topic(node, args.topic)
        if args.verb == "info":
            from workcell.ros.qos import describe_qos

            print(f"Type: {type_name}")
            for kind, infos in (("Publisher", node.get_publishers_info_by_topic(args.topic)),
                                ("Subscription", node.get_subscriptions_info_by_topic(args.topic))):
                infos = [i for i in infos if not i.node_name.startswith("_workcell_topic_")]
                print(f"{kind} count: {len(infos)}")
                for i in infos:
                    ns = i.node_namespace.rstrip("/")
                    print(f"  {ns}/{i.node_name}: {describe_qos(i.qos_profile)}")
            return 0
        return _stream(rclpy, node, args, type_name)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _stream(rclpy, node, args: argparse.Namespace, type_name: str) -> int:  # noqa: ANN001
    from rclpy.executors import ExternalShutdownException

    from workcell.ros.runner import shutdown_race

    cls = message_class(type_name)
    qos = _subscription_qos(node, args.topic)
    times: list[float] = []
    state = {"done": False, "printed": 0}

    def on_msg(msg: Any) -> None:
        if args.verb == "hz":
            times.append(time.monotonic())
            return
        print(message_to_text(msg, full=args.full))
        print("---", flush=True)
        state["printed"] += 1
        if args.once:
            state["done"] = True

    node.create_subscription(cls, args.topic, on_msg, qos, raw=args.verb == "hz")
    t_end = time.monotonic() + args.duration if args.duration > 0 else float("inf")
    last_report = time.monotonic()
    try:
        while not state["done"] and time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.05)
            now = time.monotonic()
            if args.verb == "hz" and now - last_report >= 1.0:
                last_report = now
                recent = [t for t in times if now - t <= 5.0]
                if len(recent) >= 2:
                    d = [b - a for a, b in zip(recent, recent[1:])]
                    mean = sum(d) / len(d)
                    print(f"average rate: {1.0 / mean:.2f} Hz  (min {min(d) * 1e3:.1f} ms, max {max(d) * 1e3:.1f} ms, "
                          f"window {len(recent)})", flush=True)
                else:
                    print("no new messages", flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError as exc:
        if not shutdown_race(exc):
            raise
    if args.verb == "echo" and args.once and not state["printed"]:
        return 1
    return 0
