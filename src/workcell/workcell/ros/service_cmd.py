"""Call a ROS 2 service from the command line (the wheels carry no ros2cli).

    workcell service list [-t]
    workcell service call /sim_bridge/reset_scene "{seed: 3, object_count: 4}"
    workcell service call /sim_bridge/reset_scene workcell_msgs/srv/ResetScene "{seed: 3}"

The request is YAML (a mapping of field names, nested for sub-messages; omitted fields keep
their defaults). The service type is looked up in the graph when not given. The response is
printed like `workcell topic echo` prints messages; the exit code is 1 when no server
answers within --timeout seconds.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from typing import Any

import yaml

from workcell.errors import ConfigError, InputError


def service_class(type_name: str) -> type:
    """'workcell_msgs/srv/ResetScene' -> the service class."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "srv":
        raise InputError(f"service type {type_name!r} is not of the form pkg/srv/Type")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.srv"), parts[2])
    except (ImportError, AttributeError):
        raise InputError(f"service type {type_name} is not installed in this environment") from None


def fill_message(msg: Any, values: dict, where: str = "request") -> Any:
    """Set the fields of ``msg`` from a (nested) mapping; InputError naming the bad field."""
    if not isinstance(values, dict):
        raise InputError(f"{where}: expected a mapping of field names, got {values!r}")
    fields = msg.get_fields_and_field_types()
    for key, value in values.items():
        if key not in fields:
            raise InputError(f"{where}: no field {key!r} (fields: {', '.join(fields)})")
        current = getattr(msg, key)
        try:
            if hasattr(current, "get_fields_and_field_types"):
                fill_message(current, value, f"{where}.{key}")
                continue
            ftype = fields[key]
            if ftype.startswith("sequence<") and "/" in ftype:  # sequence of messages
                pkg, name = ftype[len("sequence<"):-1].split("/")
                cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
                setattr(msg, key, [fill_message(cls(), v, f"{where}.{key}[{i}]") for i, v in enumerate(value)])
                continue
            if ftype in ("float", "double") and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            elif ftype.startswith("sequence<") and ftype[9:-1] in ("float", "double") and isinstance(value, list):
                value = [float(v) for v in value]
            setattr(msg, key, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise InputError(f"{where}.{key}: {value!r} does not fit the field type {fields[key]} ({exc})") from None
    return msg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("verb", choices=("list", "call"))
    parser.add_argument("words", nargs="*", metavar="NAME [TYPE] [REQUEST]", help="call: service name, optional type, YAML request")
    parser.add_argument("-t", "--show-types", action="store_true", help="list: also show the service types")
    parser.add_argument("--wait", type=float, default=3.0, help="seconds to wait for discovery (default 3)")
    parser.add_argument("--timeout", type=float, default=30.0, help="call: seconds to wait for the response (default 30)")


def run(args: argparse.Namespace) -> int:
    from workcell.ros.topic_cmd import _node, message_to_text

    if args.verb == "call" and not args.words:
        raise ConfigError("`workcell service call` needs a service name")
    name = args.words[0] if args.words else None
    rclpy, node = _node(args.wait if args.verb == "list" else 0.0)
    try:
        if args.verb == "list":
            for srv, types in sorted(node.get_service_names_and_types()):
                if "/_workcell_topic_" in srv:
                    continue
                print(f"{srv} [{', '.join(types)}]" if args.show_types else srv)
            return 0
        rest = args.words[1:]
        type_name = rest[0] if rest and "/srv/" in rest[0] else None
        request_text = (rest[1:] if type_name else rest) or ["{}"]
        if len(request_text) > 1:
            raise ConfigError("give the request as one YAML argument (quote it)")
        deadline = time.monotonic() + args.wait
        while type_name is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            type_name = next((t[0] for n, t in node.get_service_names_and_types() if n == name), None)
        if type_name is None:
            raise ConfigError(f"no service {name} found within {args.wait:g} s (give its type, or a longer --wait)")
        cls = service_class(type_name)
        try:
            values = yaml.safe_load(request_text[0]) or {}
        except yaml.YAMLError as exc:
            raise InputError(f"request is not valid YAML: {exc}") from None
        request = fill_message(cls.Request(), values)
        client = node.create_client(cls, name)
        if not client.wait_for_service(timeout_sec=max(args.wait, 0.1)):
            print(f"workcell service: no server for {name} within {args.wait:g} s", file=sys.stderr)
            return 1
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
        if not future.done():
            print(f"workcell service: {name} did not answer within {args.timeout:g} s", file=sys.stderr)
            return 1
        print(message_to_text(future.result()))
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
