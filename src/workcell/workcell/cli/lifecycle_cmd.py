"""Get or change the lifecycle state of a managed node (a small stand-in for `ros2 lifecycle`; no ros2cli here).

    workcell lifecycle get dreamup3d_perception               -> active [3]
    workcell lifecycle set dreamup3d_perception deactivate    -> /dreamup3d_perception: deactivate -> inactive [2]
    workcell lifecycle set /apex_tracker configure

It uses the standard lifecycle_msgs services of the node (``<node>/get_state``, ``<node>/change_state``,
``<node>/get_available_transitions``), so it works with any ROS 2 managed node. One line out; the exit code is 1,
with a one-line reason, when the node is not found (no ``get_state`` service within --wait seconds), does not
answer within --timeout seconds, does not have the transition from its current state, or refuses it.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

TRANSITIONS = ("configure", "activate", "deactivate", "cleanup", "shutdown")
PROG = "workcell lifecycle"


class LifecycleCallError(Exception):
    """A failed lifecycle request, with its one-line reason."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("verb", choices=("get", "set"), help="get: print the state; set: trigger a transition")
    parser.add_argument("node", help="node name, e.g. dreamup3d_perception or /ns/apex_tracker")
    parser.add_argument("transition", nargs="?", choices=TRANSITIONS, help="set: the transition to trigger")
    parser.add_argument("--wait", type=float, default=5.0, help="seconds to wait for the node's services (default 5)")
    parser.add_argument(
        "--timeout",
        type=float,
        default=60.0,
        help="seconds to wait for an answer (default 60: configure loads a model)",
    )


def node_name(name: str) -> str:
    """'dreamup3d_perception' -> '/dreamup3d_perception'; trailing slashes go."""
    name = name.strip().rstrip("/")
    if not name:
        raise LifecycleCallError("empty node name")
    return name if name.startswith("/") else "/" + name


class LifecycleClient:
    """Calls the lifecycle services of ``node`` from the rclpy node ``me``."""

    def __init__(self, rclpy: Any, me: Any, node: str, wait_s: float, timeout_s: float) -> None:
        from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

        self.rclpy, self.me, self.node = rclpy, me, node
        self.wait_s, self.timeout_s = wait_s, timeout_s
        self._types = {
            "get_state": GetState,
            "change_state": ChangeState,
            "get_available_transitions": GetAvailableTransitions,
        }
        self._clients: dict[str, Any] = {}

    def call(self, service: str, request: Any | None = None, timeout_s: float | None = None) -> Any:
        cls = self._types[service]
        name = f"{self.node}/{service}"
        client = self._clients.get(service)
        if client is None:
            client = self._clients[service] = self.me.create_client(cls, name)
            if not client.wait_for_service(timeout_sec=max(self.wait_s, 0.1)):
                raise LifecycleCallError(f"no lifecycle node {self.node} (no {name} service within {self.wait_s:g} s)")
        future = client.call_async(request if request is not None else cls.Request())
        timeout = self.timeout_s if timeout_s is None else timeout_s
        self.rclpy.spin_until_future_complete(self.me, future, timeout_sec=timeout)
        if not future.done() or future.result() is None:
            raise LifecycleCallError(f"{self.node} did not answer {service} within {timeout:g} s")
        return future.result()

    def state(self) -> tuple[str, int]:
        s = self.call("get_state").current_state
        return str(s.label), int(s.id)

    def set(self, transition: str) -> tuple[str, int]:
        """Trigger ``transition``; returns the state reached. LifecycleCallError when it is not available or fails."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        available = self.call("get_available_transitions").available_transitions
        match = [t for t in available if t.transition.label == transition]
        if not match:
            label, _ = self.state()
            names = sorted({t.transition.label for t in available})
            raise LifecycleCallError(
                f"{self.node} has no transition {transition!r} from state {label} "
                f"(available: {', '.join(names) or 'none'})"
            )
        t = match[0].transition
        request = ChangeState.Request(transition=Transition(id=int(t.id), label=str(t.label)))
        if not self.call("change_state", request).success:
            label, _ = self.state()
            raise LifecycleCallError(
                f"{self.node} refused {transition} (state {label}; its log and /diagnostics say why)"
            )
        return self.state()


def run(args: argparse.Namespace) -> int:
    if args.verb == "set" and args.transition is None:
        print(f"{PROG}: error: set needs a transition ({', '.join(TRANSITIONS)})", file=sys.stderr)
        return 2
    if args.verb == "get" and args.transition is not None:
        print(f"{PROG}: error: get takes no transition", file=sys.stderr)
        return 2
    from workcell.env import apply_ros_environment

    apply_ros_environment()
    import rclpy

    rclpy.init(args=[sys.argv[0]])
    me = rclpy.create_node(f"_workcell_lifecycle_{int(time.time() * 1000) % 100000}")
    try:
        client = LifecycleClient(rclpy, me, node_name(args.node), args.wait, args.timeout)
        if args.verb == "get":
            label, sid = client.state()
            print(f"{label} [{sid}]")
        else:
            label, sid = client.set(args.transition)
            print(f"{client.node}: {args.transition} -> {label} [{sid}]")
        return 0
    except LifecycleCallError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 1
    finally:
        me.destroy_node()
        rclpy.try_shutdown()
