"""An rclpy ActionClient without the lost-response race of rclpy's (Jazzy) ``send_goal_async``.

rclpy sends the goal request and only then registers the future the response completes. With a
multi-threaded executor (or a caller thread other than the executor's) the response can be taken and
handled in between: rclpy logs "Ignoring unexpected goal response" and the future never completes (seen
in a fresh-clone ``make test``: the planner's PickPlace result never came although the simulator had
placed the object). The same holds for result and cancel requests. Here one re-entrant lock covers each
request with its registration and the handling of every response, so a response is handled only after
its future exists.
"""

from __future__ import annotations

import threading

from rclpy.action import ActionClient


class SafeActionClient(ActionClient):
    """``rclpy.action.ActionClient`` whose requests and response handling are serialised (module docstring)."""

    def __init__(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003 - ActionClient's signature
        super().__init__(*args, **kwargs)
        self._request_lock = threading.RLock()

    def send_goal_async(self, goal, feedback_callback=None, goal_uuid=None):  # noqa: ANN001, ANN201
        with self._request_lock:
            return super().send_goal_async(goal, feedback_callback=feedback_callback, goal_uuid=goal_uuid)

    def _get_result_async(self, goal_handle):  # noqa: ANN001, ANN202
        with self._request_lock:
            return super()._get_result_async(goal_handle)

    def _cancel_goal_async(self, goal_handle):  # noqa: ANN001, ANN202
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)

    async def execute(self, taken_data):  # noqa: ANN001, ANN201
        with self._request_lock:  # rclpy's execute awaits nothing: the lock is not held across a suspension
            return await super().execute(taken_data)
