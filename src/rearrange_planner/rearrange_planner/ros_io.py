"""The planner's two interfaces over ROS: a camera frame source and a PickPlace action client.

Only this module and node.py import rclpy. The core (rearrange_planner.core) sees a frame
source callable and a robot callable, exactly as in-process against the simulator.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
from geometry_msgs.msg import Vector3
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from vision_msgs.msg import BoundingBox3D
from workcell_msgs.action import PickPlace

from rearrange_planner.records import PickPlaceOutcome, PickPlaceRequest
from workcell import constants as C
from workcell.errors import InputError
from workcell.records import RGBDFrame
from workcell.ros.action_client import SafeActionClient
from workcell.ros.conversions import pose_to_msg, rgbd_from_msgs, stamp_to_ns
from workcell.ros.qos import sensor_qos
from workcell.ros.sync import StampSynchronizer
from workcell.ros.tf_buffer import TfBuffer, TfListener

FAILURE_NAMES = {
    PickPlace.Result.FAILURE_NONE: "",
    PickPlace.Result.FAILURE_UNREACHABLE: "unreachable",
    PickPlace.Result.FAILURE_GRASP_MISSED: "grasp_missed",
    PickPlace.Result.FAILURE_COLLISION: "collision",
    PickPlace.Result.FAILURE_DROPPED: "dropped",
    PickPlace.Result.FAILURE_ABORTED: "aborted",
    PickPlace.Result.FAILURE_INVALID_GOAL: "invalid_goal",
}


class CameraFrames:
    """Keeps the latest synchronised colour + depth + camera_info frame (by equal stamps).

    ``fresh(timeout_s)`` returns a frame received after the call (so after the last motion
    ended), with T_world_camera from TF. Frames are converted only when asked for.
    skip: frames dropped after the call. 2, because when a motion or a scene reset returns, up
    to two older frames can still be on their way (sim_bridge finishes frame k in a second thread
    while it renders k+1); with 1, a test once saw the pre-reset layout and found nothing to do.
    Colour and depth are paired by a StampSynchronizer (thread-safe; queue of 10 per input); pairs
    completed before the first camera_info are dropped.
    """

    def __init__(self, node: Node, callback_group=None, skip: int = 2) -> None:  # noqa: ANN001
        self.node = node
        self.skip = skip
        self.tf = TfBuffer()
        self._tf_listener = TfListener(node, self.tf)
        self._cond = threading.Condition()
        self.sync = StampSynchronizer(2, self._on_pair, queue_size=10)
        self._info: CameraInfo | None = None
        self._latest: tuple[int, Image, Image, CameraInfo] | None = None
        self.count = 0
        q = sensor_qos()
        node.create_subscription(Image, C.TOPIC_COLOR_IMAGE, lambda m: self.sync.add_msg(0, m), q,
                                 callback_group=callback_group)
        node.create_subscription(Image, C.TOPIC_DEPTH_IMAGE, lambda m: self.sync.add_msg(1, m), q,
                                 callback_group=callback_group)
        node.create_subscription(CameraInfo, C.TOPIC_RGBD_INFO, self._on_info, q, callback_group=callback_group)

    def _on_pair(self, color: Image, depth: Image) -> None:
        # the sync pairs under its lock: the subscriptions can run in parallel threads (a
        # multi-threaded executor with a reentrant group), and both callbacks of one stamp must
        # not pop the same pair
        stamp = stamp_to_ns(color.header.stamp)
        with self._cond:
            if self._info is None:
                return
            self._latest = (stamp, color, depth, self._info)
            self.count += 1
            self._cond.notify_all()

    def _on_info(self, msg: CameraInfo) -> None:
        self._info = msg

    def fresh(self, timeout_s: float = 10.0) -> RGBDFrame:
        """A frame that arrived after this call (skipping ``skip`` more), as an RGBDFrame in `world`."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            target = self.count + 1 + self.skip
            while self.count < target:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise InputError(f"no synchronised colour + depth + camera_info frame on {C.TOPIC_COLOR_IMAGE} "
                                     f"within {timeout_s:.0f} s (is the camera / sim_bridge running?)")
                self._cond.wait(left)
            stamp, color, depth, info = self._latest  # type: ignore[misc]
        try:
            T = self.tf.lookup(C.FRAME_WORLD, color.header.frame_id or C.FRAME_CAMERA_OPTICAL)
        except InputError as exc:
            raise InputError(f"no transform {C.FRAME_WORLD} <- {color.header.frame_id}: {exc}") from None
        return rgbd_from_msgs(color, depth, info, T_world_camera=T)


class PickPlaceClient:
    """The Robot interface on a workcell_msgs/PickPlace action server (sim_bridge or a real driver).

    The goal carries the perceived box of the object, the place pose and the perceived boxes of
    the other objects (``obstacles``): all the driver plans from. send_object_id: put the planner's
    object id in the goal (only when the ids are the driver's own names, as with the simulator's
    ground truth, where it names the body the errors are reported on; perception ids are left out).
    on_feedback: called with each phase. A server that goes away mid-goal (the driver died) ends the
    wait with an "aborted" outcome as soon as the graph shows it gone; ``timeout_s`` bounds the wait.
    """

    def __init__(self, node: Node, action_name: str = C.ACTION_PICK_PLACE, timeout_s: float = 180.0,
                 send_object_id: bool = False, callback_group=None,  # noqa: ANN001
                 on_feedback: Callable[[str, float], None] | None = None) -> None:
        self.node = node
        self.client = SafeActionClient(node, PickPlace, action_name, callback_group=callback_group)
        self.action_name = action_name
        self.timeout_s = timeout_s
        self.send_object_id = send_object_id
        self.on_feedback = on_feedback

    def __call__(self, request: PickPlaceRequest) -> PickPlaceOutcome:
        if not self.client.wait_for_server(timeout_sec=10.0):
            return PickPlaceOutcome(False, "aborted", f"no PickPlace action server on {self.action_name}")
        goal = PickPlace.Goal()
        goal.object_id = request.object_id if self.send_object_id else ""
        goal.pick_pose = pose_to_msg(request.pick_pose)
        s = np.asarray(request.object_size, float)
        goal.object_size = Vector3(x=float(s[0]), y=float(s[1]), z=float(s[2]))
        goal.place_pose = pose_to_msg(request.place_pose)
        goal.obstacles = [BoundingBox3D(center=pose_to_msg(pose),
                                        size=Vector3(x=float(sz[0]), y=float(sz[1]), z=float(sz[2])))
                          for pose, sz in request.obstacles]
        phases: list[str] = []
        done = threading.Event()
        box: dict = {}

        def on_fb(msg) -> None:  # noqa: ANN001
            phases.append(msg.feedback.phase)
            if self.on_feedback is not None:
                self.on_feedback(msg.feedback.phase, float(msg.feedback.progress))

        def on_result(fut) -> None:  # noqa: ANN001
            box["result"] = fut.result()
            done.set()

        def on_goal(fut) -> None:  # noqa: ANN001
            handle = fut.result()
            if not handle.accepted:
                box["rejected"] = True
                done.set()
                return
            handle.get_result_async().add_done_callback(on_result)

        self.client.send_goal_async(goal, feedback_callback=on_fb).add_done_callback(on_goal)
        deadline = time.monotonic() + self.timeout_s
        gone = 0  # consecutive polls without the server in the graph
        while not done.wait(0.5):
            try:
                gone = 0 if self.client.server_is_ready() else gone + 1
            except RuntimeError:  # rclpy's RCLError: this node is shutting down
                return PickPlaceOutcome(False, "aborted", "the planner is shutting down")
            if gone >= 2:
                # the server died mid-goal (its result never comes): fail now, not at the timeout
                return PickPlaceOutcome(False, "aborted", f"the PickPlace action server on {self.action_name} "
                                                          "went away during the goal")
            if time.monotonic() > deadline:
                return PickPlaceOutcome(False, "aborted", f"no PickPlace result within {self.timeout_s:.0f} s")
        if box.get("rejected"):
            return PickPlaceOutcome(False, "aborted", "the PickPlace goal was rejected (another motion running?)")
        res = box["result"].result
        # a motion that ran to the end (released and retreated) is a completed move even when the
        # driver judges it off its own tolerance: the planner re-perceives and judges the placement
        completed = bool(res.success) or "retreat" in phases
        return PickPlaceOutcome(completed, "" if completed else FAILURE_NAMES.get(res.failure, "aborted"), res.message)


class GroundTruthObjects:
    """The oracle over ROS: /sim/ground_truth/objects (ids = simulator names) as planner objects.

    Latents are one-hot by id (an index per id seen, stable for the node's lifetime), so the
    matching is exact. ``observe()`` waits for a message received after the call.
    """

    LATENT_DIM = 64

    def __init__(self, node: Node, callback_group=None) -> None:  # noqa: ANN001
        from vision_msgs.msg import Detection3DArray

        self._cond = threading.Condition()
        self._msg = None
        self.count = 0
        self._index: dict[str, int] = {}
        node.create_subscription(Detection3DArray, C.TOPIC_GT_OBJECTS, self._on, sensor_qos(),
                                 callback_group=callback_group)

    def _on(self, msg) -> None:  # noqa: ANN001
        with self._cond:
            self._msg = msg
            self.count += 1
            self._cond.notify_all()

    def observe(self, timeout_s: float = 10.0):  # noqa: ANN201 -> Observation
        from rearrange_planner.core import objects_from_scene
        from rearrange_planner.records import Observation
        from workcell.records import SceneEstimate
        from workcell.ros.conversions import detection3d_array_to_objects

        deadline = time.monotonic() + timeout_s
        with self._cond:
            target = self.count + 2
            while self.count < target:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise InputError(f"no {C.TOPIC_GT_OBJECTS} message within {timeout_s:.0f} s")
                self._cond.wait(left)
            msg = self._msg
        objs = []
        for o in detection3d_array_to_objects(msg):
            k = self._index.setdefault(o.id, len(self._index) % self.LATENT_DIM)
            objs.append(_with_latent(o, np.eye(self.LATENT_DIM, dtype=np.float32)[k]))
        scene = SceneEstimate(stamp_ns=stamp_to_ns(msg.header.stamp), instance_mask=np.zeros((0, 0), np.uint16),
                              objects=objs)
        return Observation(objects=objects_from_scene(scene), scene=scene, stamp_ns=scene.stamp_ns)


def _with_latent(o, latent: np.ndarray):  # noqa: ANN001, ANN202
    from dataclasses import replace

    return replace(o, latent=latent)
