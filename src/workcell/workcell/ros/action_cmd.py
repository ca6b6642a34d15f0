"""Send a goal to a ROS 2 action server from the command line (no ros2cli in the wheels).

    workcell action list [-t]
    workcell action send /sim_bridge/pick_place "{object_id: sugar_box, place_pose: {position: {x: 0.1, y: 0.2}}}"
    workcell action send /sim_bridge/pick_place workcell_msgs/action/PickPlace "{...}" --feedback

The goal is YAML (nested mappings for sub-messages; omitted fields keep their defaults).
The action type is looked up in the graph when not given. Feedback is printed with
--feedback; the result is printed at the end. Exit code 0 when the goal succeeded, 1 when
it was rejected, aborted, canceled or no server answered; Ctrl-C cancels the goal.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time

import yaml

from workcell.errors import ConfigError, InputError


def action_class(type_name: str) -> type:
    """'workcell_msgs/action/PickPlace' -> the action class."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "action":
        raise InputError(f"action type {type_name!r} is not of the form pkg/action/Type")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.action"), parts[2])
    except (ImportError, AttributeError):
        raise InputError(f"action type {type_name} is not installed in this environment") from None


def _action_names_and_types(node) -> list[tuple[str, list[str]]]:  # noqa: ANN001
    from rclpy.action import get_action_names_and_types

    return get_action_names_and_types(node)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("verb", choices=("list", "send"))
    parser.add_argument("words", nargs="*", metavar="NAME [TYPE] [GOAL]", help="send: action name, optional type, YAML goal")
    parser.add_argument("-t", "--show-types", action="store_true", help="list: also show the action types")
    parser.add_argument("-f", "--feedback", action="store_true", help="send: print feedback messages")
    parser.add_argument("--wait", type=float, default=3.0, help="seconds to wait for discovery / the server (default 3)")
    parser.add_argument("--timeout", type=float, default=300.0, help="send: seconds to wait for the result (default 300)")


def _wait_for_result(rclpy, node, client, future, timeout_s: float) -> bool:  # noqa: ANN001
    """Spin until the result comes or ``timeout_s`` passes; False as soon as the action server has left the graph
    for two polls in a row (a server that dies mid-goal never sends its result)."""
    deadline = time.monotonic() + timeout_s
    gone = 0
    while not future.done() and time.monotonic() < deadline:
        rclpy.spin_until_future_complete(node, future, timeout_sec=min(0.5, max(deadline - time.monotonic(), 0.0)))
        if future.done():
            break
        gone = 0 if client.server_is_ready() else gone + 1
        if gone >= 2:
            return False
    return True


def run(args: argparse.Namespace) -> int:
    from rclpy.executors import ExternalShutdownException

    from workcell.ros.action_client import SafeActionClient as ActionClient
    from workcell.ros.service_cmd import fill_message
    from workcell.ros.topic_cmd import _node, message_to_text

    if args.verb == "send" and not args.words:
        raise ConfigError("`workcell action send` needs an action name")
    rclpy, node = _node(args.wait if args.verb == "list" else 0.0)
    try:
        if args.verb == "list":
            for name, types in sorted(_action_names_and_types(node)):
                print(f"{name} [{', '.join(types)}]" if args.show_types else name)
            return 0
        name, rest = args.words[0], args.words[1:]
        type_name = rest[0] if rest and "/action/" in rest[0] else None
        goal_text = (rest[1:] if type_name else rest) or ["{}"]
        if len(goal_text) > 1:
            raise ConfigError("give the goal as one YAML argument (quote it)")
        deadline = time.monotonic() + args.wait
        while type_name is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            type_name = next((t[0] for n, t in _action_names_and_types(node) if n == name), None)
        if type_name is None:
            raise ConfigError(f"no action {name} found within {args.wait:g} s (give its type, or a longer --wait)")
        cls = action_class(type_name)
        try:
            values = yaml.safe_load(goal_text[0]) or {}
        except yaml.YAMLError as exc:
            raise InputError(f"goal is not valid YAML: {exc}") from None
        goal = fill_message(cls.Goal(), values, "goal")
        client = ActionClient(node, cls, name)
        if not client.wait_for_server(timeout_sec=max(args.wait, 0.1)):
            print(f"workcell action: no server for {name} within {args.wait:g} s", file=sys.stderr)
            return 1

        def on_feedback(fb) -> None:  # noqa: ANN001
            if args.feedback:
                print("feedback:\n" + message_to_text(fb.feedback, indent=1), flush=True)

        send = client.send_goal_async(goal, feedback_callback=on_feedback)
        rclpy.spin_until_future_complete(node, send, timeout_sec=args.timeout)
        handle = send.result() if send.done() else None
        if handle is None or not handle.accepted:
            print(f"workcell action: goal {'rejected' if handle is not None else 'not acknowledged'} by {name}",
                  file=sys.stderr)
            return 1
        print("goal accepted", flush=True)
        result_future = handle.get_result_async()
        try:
            if not _wait_for_result(rclpy, node, client, result_future, args.timeout):
                print(f"workcell action: the server of {name} went away during the goal", file=sys.stderr)
                return 1
        except (KeyboardInterrupt, ExternalShutdownException):
            cancel = handle.cancel_goal_async()
            if rclpy.ok():
                rclpy.spin_until_future_complete(node, cancel, timeout_sec=5.0)
            print("workcell action: goal canceled", file=sys.stderr)
            return 1
        if not result_future.done():
            print(f"workcell action: no result within {args.timeout:g} s", file=sys.stderr)
            return 1
        res = result_future.result()
        from action_msgs.msg import GoalStatus

        status = {GoalStatus.STATUS_SUCCEEDED: "succeeded", GoalStatus.STATUS_ABORTED: "aborted",
                  GoalStatus.STATUS_CANCELED: "canceled"}.get(res.status, f"status {res.status}")
        print(f"result ({status}):\n" + message_to_text(res.result, indent=1))
        ok = res.status == GoalStatus.STATUS_SUCCEEDED
        return 0 if ok and getattr(res.result, "success", True) else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
