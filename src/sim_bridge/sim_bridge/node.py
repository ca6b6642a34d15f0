"""The sim_bridge ROS 2 node: thin glue between SimRunner (sim_bridge.runner) and ROS.

Publishes (names in workcell.constants, contract in ../shared/CONVENTIONS.md):
colour rgb8 + aligned depth 16UC1 mm + both camera_info (same stamp, sensor QoS),
/joint_states, /tf_static (world -> panda_link0, world -> camera_link ->
camera_color_optical_frame; with a hand camera world -> camera_link goes on /tf),
/sim/ground_truth/instance_mask and /sim/ground_truth/objects (by default only while one of
them has a subscriber: ground_truth_on_demand), /diagnostics.
Serves /sim_bridge/reset_scene and the /sim_bridge/pick_place action (feedback per phase;
the motion runs in the sim thread, frames keep coming while the arm moves).
"""

from __future__ import annotations

import threading
import time
from dataclasses import fields

import numpy as np
from geometry_msgs.msg import PoseWithCovariance, Vector3
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, JointState
from tf2_msgs.msg import TFMessage
from vision_msgs.msg import BoundingBox3D, Detection3D, Detection3DArray, ObjectHypothesis, ObjectHypothesisWithPose
from workcell_msgs.action import PickPlace
from workcell_msgs.srv import ResetScene

from sim_bridge.core.camera import R_LINK_OPTICAL
from sim_bridge.core.pickplace import Box
from sim_bridge.core.workcell import SimFrame
from sim_bridge.runner import PARAMETER_HELP, BridgeConfig, SimRunner
from workcell import constants as C
from workcell.errors import ConfigError, WorkcellError
from workcell.geometry import yaw_of_quaternion
from workcell.records import Pose
from workcell.ros.conversions import (
    camera_model_to_info,
    make_header,
    mask_to_image,
    matrix_to_transform_stamped,
    meters_to_depth_image,
    msg_to_pose,
    numpy_to_image,
    pose_to_msg,
)
from workcell.ros.diagnostics import NodeStats, attach_diagnostics
from workcell.ros.qos import latched_qos, reliable_qos, sensor_qos
from workcell.ros.runner import publish_feedback


def declare_config(node: Node) -> BridgeConfig:
    """One read-only, described ROS parameter per BridgeConfig field; validated."""
    from rclpy.exceptions import ParameterException

    defaults = BridgeConfig()
    values = {}
    try:
        _declare_all(node, defaults, values)
    except (ParameterException, TypeError, ValueError) as exc:
        raise ConfigError(f"bad parameter: {exc}") from exc
    cfg = BridgeConfig(**values)
    cfg.validate()
    return cfg


def _declare_all(node: Node, defaults: BridgeConfig, values: dict) -> None:
    for f in fields(BridgeConfig):
        default = getattr(defaults, f.name)
        if isinstance(default, list) and not default:
            desc = ParameterDescriptor(description=PARAMETER_HELP[f.name], read_only=True,
                                       type=ParameterType.PARAMETER_STRING_ARRAY)
            values[f.name] = list(node.declare_parameter(f.name, Parameter.Type.STRING_ARRAY, desc).value or [])
            continue
        # floats also accept integers (rate_hz:=15)
        desc = ParameterDescriptor(description=PARAMETER_HELP[f.name], read_only=True,
                                   dynamic_typing=isinstance(default, float))
        v = node.declare_parameter(f.name, default, desc).value
        if isinstance(default, float):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"parameter {f.name} must be a number, got {v!r}")
            v = float(v)
        values[f.name] = list(v) if isinstance(default, list) else v


class SimBridgeNode(Node):
    """The simulator as a ROS 2 node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("sim_bridge")
        self.cfg = declare_config(self)
        self.stats = NodeStats(name=self.get_fully_qualified_name(), hardware_id="sim_bridge")
        group = ReentrantCallbackGroup()
        sq = sensor_qos()
        self.pub_color = self.create_publisher(Image, C.TOPIC_COLOR_IMAGE, sq)
        self.pub_color_info = self.create_publisher(CameraInfo, C.TOPIC_COLOR_INFO, sq)
        self.pub_depth = self.create_publisher(Image, C.TOPIC_DEPTH_IMAGE, sq)
        self.pub_depth_info = self.create_publisher(CameraInfo, C.TOPIC_DEPTH_INFO, sq)
        self.pub_joints = self.create_publisher(JointState, C.TOPIC_JOINT_STATES, reliable_qos(10))
        self.pub_tf = self.create_publisher(TFMessage, C.TOPIC_TF, reliable_qos(100))
        self.pub_tf_static = self.create_publisher(TFMessage, C.TOPIC_TF_STATIC, latched_qos())
        self.pub_gt_mask = self.create_publisher(Image, C.TOPIC_GT_INSTANCE_MASK, sq)
        self.pub_gt_objects = self.create_publisher(Detection3DArray, C.TOPIC_GT_OBJECTS, sq)
        self._T_link_opt = np.eye(4)
        self._T_link_opt[:3, :3] = R_LINK_OPTICAL
        self.runner = SimRunner(self.cfg, on_frame=self._publish_frame, on_joints=self._publish_joints,
                                clock_ns=lambda: self.get_clock().now().nanoseconds,
                                want_ground_truth=self._ground_truth_subscribed)
        self.runner.start()
        self.stats.set_value("renderer", self.runner.wc.renderer_name)
        self.stats.set_value("egl_shadow_map", self.runner.wc.egl_shadows)
        self.stats.set_value("resolution", self.cfg.resolution)
        self._publish_static_tf()
        self.create_service(ResetScene, C.SERVICE_RESET_SCENE, self._on_reset, callback_group=group)
        self._action = ActionServer(self, PickPlace, C.ACTION_PICK_PLACE, execute_callback=self._on_pick_place,
                                    goal_callback=self._on_goal, cancel_callback=lambda _g: CancelResponse.ACCEPT,
                                    callback_group=group)
        self._motion_lock = threading.Lock()
        attach_diagnostics(self, self.stats)
        self.create_timer(1.0, self._update_stats)
        self.get_logger().info(f"sim_bridge up: {self.cfg.resolution} at {self.cfg.rate_hz} Hz, renderer "
                               f"{self.runner.wc.renderer_name} (shadow map {self.runner.wc.egl_shadows}), scene seed {self.cfg.scene_seed}")

    # --- publishing (sim thread) -----------------------------------------------------------------
    def _ground_truth_subscribed(self) -> bool:
        """Someone takes /sim/ground_truth/* (asked by the runner once per frame when
        ground_truth_on_demand: without a subscriber the mask pass is skipped)."""
        return self.pub_gt_mask.get_subscription_count() > 0 or self.pub_gt_objects.get_subscription_count() > 0

    def _publish_static_tf(self) -> None:
        T_base = np.eye(4)
        T_base[:3, 3] = self.runner.wc.cfg.robot_base
        T_link_opt = self._T_link_opt
        now = self.get_clock().now().nanoseconds
        tfs = [matrix_to_transform_stamped(T_base, C.FRAME_WORLD, C.FRAME_ROBOT_BASE, now),
               matrix_to_transform_stamped(T_link_opt, C.FRAME_CAMERA_LINK, C.FRAME_CAMERA_OPTICAL, now)]
        if self.cfg.camera_mount == "stand":
            T_world_link = self.runner.camera.T_world_camera @ np.linalg.inv(T_link_opt)
            tfs.append(matrix_to_transform_stamped(T_world_link, C.FRAME_WORLD, C.FRAME_CAMERA_LINK, now))
        self.pub_tf_static.publish(TFMessage(transforms=tfs))

    def _publish_frame(self, shot: SimFrame, stamp: int) -> None:
        t0 = time.monotonic()
        f = shot.frame
        color = numpy_to_image(f.rgb, C.ENCODING_COLOR, stamp, C.FRAME_CAMERA_OPTICAL)
        depth = meters_to_depth_image(f.depth, stamp, C.FRAME_CAMERA_OPTICAL)
        info = camera_model_to_info(f.camera, stamp)
        if self.cfg.camera_mount == "hand":
            T_world_link = f.T_world_camera @ np.linalg.inv(self._T_link_opt)
            self.pub_tf.publish(TFMessage(transforms=[matrix_to_transform_stamped(
                T_world_link, C.FRAME_WORLD, C.FRAME_CAMERA_LINK, stamp)]))
        self.pub_color.publish(color)
        self.pub_depth.publish(depth)
        self.pub_color_info.publish(info)
        self.pub_depth_info.publish(info)
        if self.cfg.publish_ground_truth and shot.has_masks:
            self.pub_gt_mask.publish(mask_to_image(shot.instance_mask, stamp, C.FRAME_CAMERA_OPTICAL))
            self.pub_gt_objects.publish(self._objects_msg(shot, stamp))
        self.stats.frame_in()
        self.stats.frame_out(latency_s=time.monotonic() - t0)

    def _objects_msg(self, shot: SimFrame, stamp: int) -> Detection3DArray:
        header = make_header(C.FRAME_WORLD, stamp)
        dets = []
        for o in shot.objects:
            pose = pose_to_msg(o.pose)
            hyp = ObjectHypothesisWithPose(hypothesis=ObjectHypothesis(class_id=o.class_id, score=1.0),
                                           pose=PoseWithCovariance(pose=pose))
            size = Vector3(x=float(o.size[0]), y=float(o.size[1]), z=float(o.size[2]))
            dets.append(Detection3D(header=header, results=[hyp], bbox=BoundingBox3D(center=pose, size=size), id=o.name))
        return Detection3DArray(header=header, detections=dets)

    def _publish_joints(self, names, q, dq, eff, stamp: int) -> None:
        msg = JointState(header=make_header("", stamp), name=list(names), position=[float(x) for x in q],
                         velocity=[float(x) for x in dq], effort=[float(x) for x in eff])
        self.pub_joints.publish(msg)

    def _update_stats(self) -> None:
        r = self.runner
        self.stats.set_value("camera_rate_hz", f"{r.frame_rate():.1f}")
        if r.render_s:
            self.stats.set_value("render_ms_median", f"{1000 * float(np.median(r.render_s[-50:])):.1f}")
        self.stats.set_value("sim_time_s", f"{r.wc.sim_time:.2f}")
        self.stats.set_value("busy", r.busy or "idle")
        if r.error:
            self.stats.set_error(r.error)
            self.get_logger().error(r.error)
            r.error = ""

    # --- services and actions (executor threads) ----------------------------------------------------
    def _on_reset(self, req: ResetScene.Request, res: ResetScene.Response) -> ResetScene.Response:
        try:
            objs = self.runner.reset(int(req.seed), names=list(req.object_names), n_objects=int(req.object_count),
                                     object_set=req.object_set or "train").result(timeout=60.0)
        except (WorkcellError, TimeoutError) as exc:
            reason = self.stats.rejected(exc)
            self.get_logger().warning(f"reset_scene refused: {reason}")
            res.success, res.message = False, str(exc)
            return res
        res.success, res.message = True, f"scene {req.seed}: {', '.join(o.name for o in objs)}"
        res.object_ids = [o.name for o in objs]
        res.class_ids = [o.class_id for o in objs]
        res.poses = [pose_to_msg(o.pose) for o in objs]
        res.sizes = [Vector3(x=float(o.size[0]), y=float(o.size[1]), z=float(o.size[2])) for o in objs]
        self.stats.set_value("scene", res.message)
        return res

    def _on_goal(self, goal: PickPlace.Goal) -> GoalResponse:
        if self._motion_lock.locked():
            self.stats.rejected("pick_place goal while another runs")
            self.get_logger().warning("pick_place goal rejected: another motion is running")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_pick_place(self, goal_handle) -> PickPlace.Result:  # noqa: ANN001
        result = PickPlace.Result()
        g = goal_handle.request
        with self._motion_lock:
            try:
                # the action plans from the goal alone (sim_bridge.core.pickplace): the perceived box,
                # the place pose and the perceived boxes of the other objects; object_id names it
                place = msg_to_pose(g.place_pose)
                kw = {"name": g.object_id, "place_xy": place.position[:2],
                      "place_yaw": yaw_of_quaternion(place.quaternion), "pick_pose": msg_to_pose(g.pick_pose),
                      "size": np.array([g.object_size.x, g.object_size.y, g.object_size.z]),
                      "obstacles": [Box(msg_to_pose(b.center), np.array([b.size.x, b.size.y, b.size.z]))
                                    for b in g.obstacles]}
            except WorkcellError as exc:
                self.stats.rejected(exc)
                result.success, result.failure, result.message = False, PickPlace.Result.FAILURE_INVALID_GOAL, str(exc)
                goal_handle.abort()
                return result

            def feedback(phase: str, progress: float) -> None:
                publish_feedback(goal_handle, PickPlace.Feedback(phase=phase, progress=float(progress)))

            try:
                res = self.runner.pick_place(feedback=feedback, should_abort=lambda: goal_handle.is_cancel_requested,
                                             **kw).result(timeout=300.0)
            except (WorkcellError, TimeoutError) as exc:
                self.stats.rejected(exc)
                self.get_logger().warning(f"pick_place failed: {exc}")
                result.success, result.failure, result.message = False, PickPlace.Result.FAILURE_ABORTED, str(exc)
                goal_handle.abort()
                return result
        result.success = bool(res.success)
        result.failure = int(res.failure)
        result.message = res.message
        if res.final_pose is not None:
            result.final_pose = pose_to_msg(res.final_pose)
        else:
            result.final_pose = pose_to_msg(Pose.identity())
        result.position_error = float(res.position_error) if np.isfinite(res.position_error) else -1.0
        result.yaw_error = float(res.yaw_error) if np.isfinite(res.yaw_error) else -1.0
        self.stats.set_value("last_pick_place", res.message)
        self.get_logger().info(f"pick_place: {res.message}")
        if goal_handle.is_cancel_requested:
            goal_handle.canceled()
        elif res.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return result

    def destroy_node(self) -> None:
        self.runner.stop()
        super().destroy_node()


class _Executor:
    """A MultiThreadedExecutor made only once rclpy is initialised (spin_node inits it)."""

    def add_node(self, node: Node) -> None:
        self.ex = MultiThreadedExecutor(num_threads=4)
        self.ex.add_node(node)

    def spin(self) -> None:
        self.ex.spin()


def usage() -> str:
    defaults = BridgeConfig()
    lines = ["usage: sim_bridge [--ros-args -p NAME:=VALUE ... | --params-file ros_ws/config/sim_bridge.yaml]", "",
             (__doc__ or "").strip(), "", "parameters (read-only, validated at start):"]
    for f in fields(BridgeConfig):
        lines.append(f"  {f.name} (default {getattr(defaults, f.name)!r}): {PARAMETER_HELP[f.name]}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``sim_bridge`` console script."""
    import sys

    from workcell.ros.runner import spin_node

    args = sys.argv[1:] if argv is None else argv[1:]
    own = args[: args.index("--ros-args")] if "--ros-args" in args else args
    if "-h" in own or "--help" in own:
        print(usage())
        return 0

    return spin_node(SimBridgeNode, argv, executor=_Executor())


if __name__ == "__main__":
    import sys

    sys.exit(main())
