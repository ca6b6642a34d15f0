"""The ``main()`` of every workcell node: init, spin, clean shutdown, exit code.

    def main(argv: list[str] | None = None) -> int:
        return spin_node(MyNode, argv)

- fills in the workcell ROS environment defaults before ``rclpy.init`` (discovery range,
  shared-memory profile) when the node was started by hand;
- Ctrl-C (SIGINT) and SIGTERM end the spin cleanly and return 0 (rclpy's own signal
  handlers shut the context down; we catch what they raise, including the RuntimeError
  rclpy raises when the signal interrupts the take of a message);
- a WorkcellError raised while building the node (bad parameter, missing checkpoint)
  is logged as one line and returns 1, never a traceback.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable

from workcell.env import apply_ros_environment
from workcell.errors import WorkcellError


def spin_node(make_node: Callable[[], object], argv: list[str] | None = None, executor: object | None = None) -> int:
    """Create the node with ``make_node()`` and spin it until shutdown. Returns the exit code."""
    apply_ros_environment()
    import rclpy
    from rclpy.executors import ExternalShutdownException

    interrupted = _watch_sigint()
    rclpy.init(args=sys.argv if argv is None else argv)
    node = None
    code = 0
    try:
        node = make_node()
        if executor is None:
            rclpy.spin(node)
        else:
            executor.add_node(node)  # type: ignore[attr-defined]
            executor.spin()  # type: ignore[attr-defined]
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except RuntimeError as exc:
        if not shutdown_race(exc, interrupted):
            raise
        code = 0
    except WorkcellError as exc:
        name = node.get_name() if node is not None else _node_name_from_args(sys.argv if argv is None else argv)  # type: ignore[attr-defined]
        print(f"[{name}] error: {exc}", file=sys.stderr)
        code = 1
    finally:
        # a second Ctrl-C (or a late KeyboardInterrupt of the first) may arrive while we clean up
        for step in (lambda: node is not None and node.destroy_node(), rclpy.try_shutdown):  # type: ignore[attr-defined]
            try:
                step()
            except (KeyboardInterrupt, ExternalShutdownException):
                pass
            except Exception:  # noqa: BLE001 - best effort during shutdown
                pass
    return code


def shutdown_race(exc: BaseException, interrupted: threading.Event | None = None) -> bool:
    """True when ``exc``, raised by rclpy while spinning, is the shutdown race of a Ctrl-C / SIGTERM, a normal end:
    a RuntimeError once the context is shut down (or SIGINT has arrived). Two forms are known: when the signal lands
    while the executor converts a taken message, pybind11 raises "Unable to convert call argument '0' to Python
    object"; when rclpy's handler shuts the context down while spin() builds its next wait set, RCLError (a
    RuntimeError) "failed to initialize wait set: the given context is not valid". Otherwise it is a real error."""
    import rclpy

    return isinstance(exc, RuntimeError) and (not rclpy.ok() or (interrupted is not None and interrupted.is_set()))


def context_is_down(exc: BaseException) -> bool:
    """True when ``exc`` is rclpy's error for a publish on a context that has been shut down: the process is ending
    (a Ctrl-C / SIGTERM while a frame or a goal is processed), not a fault to report."""
    text = str(exc)  # rclpy's RCLError carries rcl's message only
    return isinstance(exc, RuntimeError) and ("context is invalid" in text or "publisher is invalid" in text)


def publish_feedback(goal_handle: object, feedback: object) -> bool:
    """``goal_handle.publish_feedback(feedback)``; False (and nothing raised) when the node is shutting down."""
    try:
        goal_handle.publish_feedback(feedback)  # type: ignore[attr-defined]
    except RuntimeError as exc:
        if context_is_down(exc):
            return False
        raise
    return True


def _watch_sigint() -> threading.Event:
    """An Event set when SIGINT arrives (the Python handler still raises KeyboardInterrupt)."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        return flag
    prev = signal.getsignal(signal.SIGINT)

    def on_sigint(signum: int, frame: object) -> None:
        flag.set()
        if callable(prev):
            prev(signum, frame)
        else:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)
    return flag


def _node_name_from_args(argv: list[str]) -> str:
    """The node name for messages before the node exists: ``-r __node:=x`` or the program name."""
    for a in argv:
        if a.startswith("__node:=") or a.startswith("__name:="):
            return a.split(":=", 1)[1]
    import os

    return os.path.basename(argv[0]) if argv else "node"
