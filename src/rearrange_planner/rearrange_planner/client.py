"""A small client of the running stack (used by the demo and the ROS tests).

It resets the simulated scene, sets the goal, and runs the rearrangement, waiting on the
services and the action with timeouts; it also keeps the latest colour image, ground-truth
mask/objects and the planner's published perception for reports.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable

import numpy as np
import rclpy
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection3DArray
from workcell_msgs.action import Rearrange
from workcell_msgs.srv import ResetScene, SetGoal

from workcell import constants as C
from workcell.errors import WorkcellError
from workcell.ros.action_client import SafeActionClient
from workcell.ros.conversions import detection3d_array_to_objects, image_to_mask, image_to_numpy, stamp_to_ns
from workcell.ros.qos import reliable_qos, sensor_qos

FRAME_BUFFER = 48  # camera frames kept by stamp (640x480: about 60 MB with the ground-truth masks)
HISTORY = 64  # planner outputs kept per topic (its 640x480 masks: about 40 MB)


class StackClient:
    """Client node of sim_bridge + rearrange_planner, spun in a background thread.

    Use as a context manager after ``rclpy.init()``.
    """

    def __init__(self, name: str = "rearrange_demo_client") -> None:
        self.node = Node(name)
        self.reset_cli = self.node.create_client(ResetScene, C.SERVICE_RESET_SCENE)
        self.goal_cli = self.node.create_client(SetGoal, C.SERVICE_SET_GOAL)
        self.action = SafeActionClient(self.node, Rearrange, C.ACTION_REARRANGE)
        self.latest: dict[str, object] = {}
        # the planner's outputs, the last HISTORY of each topic (an episode publishes a few tens; a soak runs for hours)
        self.history: dict[str, deque[tuple[float, object]]] = {}
        # the last FRAME_BUFFER camera / ground-truth mask messages by header stamp (about 3-5 s):
        # figures show the very frame a perception output was computed from
        self.frames: dict[str, OrderedDict[int, object]] = {C.TOPIC_COLOR_IMAGE: OrderedDict(),
                                                            C.TOPIC_GT_INSTANCE_MASK: OrderedDict()}
        self._lock = threading.Lock()
        from rearrange_planner.node import TOPIC_MASK, TOPIC_OBJECTS

        for topic, typ, qos in ((C.TOPIC_COLOR_IMAGE, Image, sensor_qos()), (C.TOPIC_GT_INSTANCE_MASK, Image, sensor_qos()),
                                (C.TOPIC_GT_OBJECTS, Detection3DArray, sensor_qos()),
                                (TOPIC_OBJECTS, Detection3DArray, reliable_qos(10)), (TOPIC_MASK, Image, reliable_qos(10))):
            self.node.create_subscription(typ, topic, lambda m, t=topic: self._keep(t, m), qos)
        self.executor = MultiThreadedExecutor(num_threads=2)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _keep(self, topic: str, msg: object) -> None:
        with self._lock:
            self.latest[topic] = (time.monotonic(), msg)
            if topic.startswith("/rearrange_planner/"):
                self.history.setdefault(topic, deque(maxlen=HISTORY)).append((time.monotonic(), msg))
            buf = self.frames.get(topic)
            if buf is not None:
                buf[stamp_to_ns(msg.header.stamp)] = msg  # type: ignore[attr-defined]
                while len(buf) > FRAME_BUFFER:
                    buf.popitem(last=False)

    def __enter__(self) -> StackClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()

    # --- waiting --------------------------------------------------------------------------------
    def wait_ready(self, timeout_s: float = 120.0, alive: Callable[[], bool] | None = None) -> None:
        """Until the services and the action server are up and a camera frame arrived.

        alive: returns False when the launched processes died (stop waiting at once)."""
        deadline = time.monotonic() + timeout_s
        for what, ok in (("sim_bridge reset_scene", lambda: self.reset_cli.wait_for_service(timeout_sec=1.0)),
                         ("rearrange_planner set_goal", lambda: self.goal_cli.wait_for_service(timeout_sec=1.0)),
                         ("rearrange_planner rearrange", lambda: self.action.wait_for_server(timeout_sec=1.0)),
                         ("a camera frame", lambda: C.TOPIC_COLOR_IMAGE in self.latest)):
            while not ok():
                if alive is not None and not alive():
                    raise WorkcellError(f"the launched processes stopped while waiting for {what}")
                if time.monotonic() > deadline:
                    raise WorkcellError(f"timed out after {timeout_s:.0f} s waiting for {what}")
                time.sleep(0.2)

    def _call(self, cli, req, timeout_s: float, server_wait_s: float = 5.0):  # noqa: ANN001, ANN202
        """One service call. Fails with a WorkcellError, never hangs: when no server offers the service
        within ``server_wait_s``, when the server goes away before answering (its process died), or
        after ``timeout_s``."""
        if not cli.wait_for_service(timeout_sec=min(server_wait_s, timeout_s)):
            raise WorkcellError(f"no server offers {cli.srv_name} (is its node running?)")
        fut = cli.call_async(req)
        done = threading.Event()
        fut.add_done_callback(lambda _f: done.set())
        deadline = time.monotonic() + timeout_s
        gone = 0  # consecutive polls without a server in the graph (one is not enough under load)
        while not done.wait(0.25):
            try:
                gone = 0 if cli.service_is_ready() else gone + 1
            except RuntimeError:  # rclpy's RCLError: this node is shutting down
                raise WorkcellError(f"the client stopped while waiting for {cli.srv_name}") from None
            if gone >= 3:
                cli.remove_pending_request(fut)
                raise WorkcellError(f"the server of {cli.srv_name} went away before answering (its node stopped)")
            if time.monotonic() > deadline:
                cli.remove_pending_request(fut)
                raise WorkcellError(f"no answer from {cli.srv_name} within {timeout_s:.0f} s")
        return fut.result()

    # --- commands -------------------------------------------------------------------------------
    def reset_scene(self, seed: int, names: list[str], timeout_s: float = 60.0) -> ResetScene.Response:
        req = ResetScene.Request(seed=int(seed), object_names=list(names))
        res = self._call(self.reset_cli, req, timeout_s)
        if not res.success:
            raise WorkcellError(f"reset_scene failed: {res.message}")
        return res

    def set_goal(self, timeout_s: float = 120.0, **fields: object) -> SetGoal.Response:
        res = self._call(self.goal_cli, SetGoal.Request(**fields), timeout_s)
        if not res.success:
            raise WorkcellError(f"set_goal failed: {res.message}")
        return res

    def rearrange(self, max_steps: int = 0, on_feedback: Callable[[Rearrange.Feedback], None] | None = None,
                  timeout_s: float = 900.0, alive: Callable[[], bool] | None = None) -> Rearrange.Result:
        """Send a Rearrange goal and wait for its result. ``alive``: polled while waiting; when it turns false
        (the launched processes stopped) the wait ends with a WorkcellError at once, not at ``timeout_s``."""
        done = threading.Event()
        box: dict = {}

        def on_goal(fut) -> None:  # noqa: ANN001
            h = fut.result()
            if not h.accepted:
                box["rejected"] = True
                done.set()
                return
            h.get_result_async().add_done_callback(lambda f: (box.__setitem__("result", f.result().result), done.set()))

        self.action.send_goal_async(
            Rearrange.Goal(max_steps=int(max_steps)),
            feedback_callback=(lambda m: on_feedback(m.feedback)) if on_feedback else None,
        ).add_done_callback(on_goal)
        deadline = time.monotonic() + timeout_s
        while not done.wait(0.5):
            if alive is not None and not alive():
                raise WorkcellError("the launched processes stopped during the rearrangement")
            if time.monotonic() > deadline:
                raise WorkcellError(f"the rearrangement did not finish within {timeout_s:.0f} s")
        if box.get("rejected"):
            raise WorkcellError("the rearrange goal was rejected (another one running?)")
        return box["result"]

    # --- what the client saw --------------------------------------------------------------------
    def wait_fresh(self, topic: str, after: float, timeout_s: float = 30.0) -> object:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                got = self.latest.get(topic)
            if got is not None and got[0] > after:
                return got[1]
            time.sleep(0.05)
        raise WorkcellError(f"no message on {topic} within {timeout_s:.0f} s")

    def snapshot(self, timeout_s: float = 30.0) -> dict:
        """Colour image, ground-truth mask and objects received after this call."""
        t = time.monotonic()
        rgb = image_to_numpy(self.wait_fresh(C.TOPIC_COLOR_IMAGE, t, timeout_s))  # type: ignore[arg-type]
        gt_mask = image_to_mask(self.wait_fresh(C.TOPIC_GT_INSTANCE_MASK, t, timeout_s))  # type: ignore[arg-type]
        gt = detection3d_array_to_objects(self.wait_fresh(C.TOPIC_GT_OBJECTS, t, timeout_s))  # type: ignore[arg-type]
        return {"rgb": np.ascontiguousarray(rgb), "gt_mask": gt_mask,
                "gt": {o.id: o for o in gt}}

    def frame_at(self, stamp_ns: int, wait_s: float = 2.0) -> dict | None:
        """The colour image and ground-truth mask stamped ``stamp_ns`` if still buffered (None if not)."""
        deadline = time.monotonic() + wait_s
        while True:
            with self._lock:
                rgb = self.frames[C.TOPIC_COLOR_IMAGE].get(stamp_ns)
                gt = self.frames[C.TOPIC_GT_INSTANCE_MASK].get(stamp_ns)
            if rgb is not None and gt is not None:
                return {"rgb": np.ascontiguousarray(image_to_numpy(rgb)), "gt_mask": image_to_mask(gt), "stamp_ns": stamp_ns}
            if time.monotonic() > deadline:
                return None
            time.sleep(0.05)

    def planner_view(self, after: float = 0.0, first: bool = False, stamp_ns: int | None = None,
                     wait_s: float = 3.0) -> dict:
        """The planner's published perception (objects and instance mask) received after ``after``
        (monotonic time), chosen by the header stamp of the frame it was computed from: the one
        stamped ``stamp_ns`` (waited for up to ``wait_s``), else the latest frame, or the earliest
        with ``first``. Empty if none. Stamps, not arrival order: a message delivered late must not
        stand for a later frame (the demo figure once showed a mask of another layout)."""
        from rearrange_planner.node import TOPIC_MASK, TOPIC_OBJECTS

        def st(msg) -> int:  # noqa: ANN001
            return stamp_to_ns(msg.header.stamp)

        def pick(topic: str):  # noqa: ANN202
            deadline = time.monotonic() + wait_s
            while True:
                with self._lock:
                    got = [m for t, m in self.history.get(topic, []) if t > after]
                if stamp_ns is not None:
                    hit = [m for m in got if st(m) == stamp_ns]
                    if hit or time.monotonic() > deadline:
                        return hit[-1] if hit else None
                    time.sleep(0.05)
                    continue
                return (min(got, key=st) if first else max(got, key=st)) if got else None

        objs, mask = pick(TOPIC_OBJECTS), pick(TOPIC_MASK)
        return {"objects": detection3d_array_to_objects(objs) if objs else [],
                "mask": image_to_mask(mask) if mask else None, "stamp_ns": st(mask) if mask else None}


def init_ros() -> bool:
    """rclpy.init() with the workcell environment; True if this call initialised rclpy."""
    from workcell.env import apply_ros_environment

    apply_ros_environment()
    if not rclpy.ok():
        rclpy.init()
        return True
    return False
