"""The rearrange_planner ROS 2 node: thin glue around rearrange_planner.core.

Serves
- ``/rearrange_planner/set_goal`` (workcell_msgs/SetGoal): the goal scene from the next camera
  frame, from a frame of a bag (path + stamp), or from image files; parsed by perception.
- ``/rearrange_planner/rearrange`` (workcell_msgs/Rearrange action): runs the heuristic policy
  (feedback: step, object, phase), moving objects with the ``/sim_bridge/pick_place`` action
  (any driver offering workcell_msgs/PickPlace works: parameter ``pick_place_action``).
Publishes what it perceived last on ``/rearrange_planner/objects`` (Detection3DArray),
``/rearrange_planner/instance_mask`` and ``/rearrange_planner/latents`` (recorded in bags, for
reports and offline evaluation), and its health on ``/diagnostics``.

Perception runs in-process on camera frames (parameter ``perception``: a workcell.pipelines
name, or ``oracle`` for the simulator's ground-truth objects). Why not the perception node's
topics: a goal given as a bag frame or image files must be parsed by exactly the same model as
the live frames for the latents to be comparable, and a re-perception after a move must use a
frame taken after the move ended; both are simplest and safest with the pipeline in-process.
"""

from __future__ import annotations

import math
import threading
from dataclasses import replace

import numpy as np
from geometry_msgs.msg import Vector3
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection3DArray
from workcell_msgs.action import Rearrange
from workcell_msgs.msg import ObjectLatents
from workcell_msgs.srv import SetGoal

from rearrange_planner.config import MatchConfig, PlannerConfig, ToleranceConfig
from rearrange_planner.core import PipelinePerception, Rearranger, goal_from_observation
from rearrange_planner.frames import frame_from_bag, frame_from_files
from rearrange_planner.policy import at_goal, yaw_error
from rearrange_planner.records import EpisodeResult, Goal, Observation, PickPlaceRequest, StepRecord
from rearrange_planner.ros_io import CameraFrames, GroundTruthObjects, PickPlaceClient
from workcell import constants as C
from workcell.errors import ConfigError, InputError, WorkcellError
from workcell.ros.conversions import (
    mask_to_image,
    ns_to_stamp,
    pose_to_msg,
    scene_to_detection3d_array,
    scene_to_latents,
)
from workcell.ros.diagnostics import NodeStats, attach_diagnostics
from workcell.ros.qos import reliable_qos
from workcell.ros.runner import publish_feedback

NS = "/rearrange_planner"
TOPIC_OBJECTS = NS + "/objects"
TOPIC_MASK = NS + "/instance_mask"
TOPIC_LATENTS = NS + "/latents"

# name -> (default, description); every tunable is a declared parameter
PARAMETERS: dict[str, tuple[object, str]] = {
    "perception": ("dreamup3d", "perception pipeline run on camera frames (workcell.pipelines name) or 'oracle' "
                                "(the simulator's /sim/ground_truth/objects)"),
    "checkpoint": ("", "checkpoint of the learned pipeline; empty: the shipped one"),
    "match_metric": ("cosine", "latent distance for matching: cosine | l2"),
    "match_max_cost": (0.5, "a match whose latent distance exceeds this is rejected"),
    "match_ambiguity_margin": (0.05, "a match with a rival within this cost margin is reported ambiguous"),
    "position_tolerance_m": (0.02, "an object within this planar distance of its goal is placed"),
    "yaw_tolerance_deg": (15.0, "yaw tolerance (symmetry-aware) of a placed object"),
    "check_yaw": (True, "whether the yaw counts for 'placed'"),
    "max_steps": (0, "pick-and-place attempts per rearrangement; 0: 3 x objects + 2"),
    "max_retries": (2, "failed attempts per object before it is given up"),
    "pick_place_action": (C.ACTION_PICK_PLACE, "the workcell_msgs/PickPlace action server to use"),
    "pick_place_timeout_s": (180.0, "seconds to wait for one pick-and-place"),
    "frame_timeout_s": (15.0, "seconds to wait for a fresh camera frame"),
}


class RearrangePlannerNode(Node):
    """Thin ROS glue: parameters -> PlannerConfig, messages <-> records, core calls."""

    def __init__(self, **overrides: object) -> None:
        super().__init__("rearrange_planner")
        for name, (default, desc) in PARAMETERS.items():
            self.declare_parameter(name, overrides.get(name, default), ParameterDescriptor(description=desc))
        self.add_on_set_parameters_callback(self._validate)
        self.stats = NodeStats(name=self.get_fully_qualified_name(), hardware_id="rearrange_planner")
        attach_diagnostics(self, self.stats)
        self._io = ReentrantCallbackGroup()
        self._cmd = MutuallyExclusiveCallbackGroup()
        self._busy = threading.Lock()
        self.goal: Goal | None = None
        self._feedback = None  # (goal_handle, step, budget) while a rearrangement runs
        self.perception_name = str(self.get_parameter("perception").value)
        self.config = self._planner_config()
        self.frames = CameraFrames(self, callback_group=self._io)
        self.oracle = GroundTruthObjects(self, callback_group=self._io) if self.perception_name == "oracle" else None
        if self.oracle is None:
            from workcell.pipelines import make_pipeline

            ckpt = str(self.get_parameter("checkpoint").value)
            pipeline = make_pipeline(self.perception_name, **({"checkpoint": ckpt} if ckpt else {}))
            timeout = float(self.get_parameter("frame_timeout_s").value)
            self.pipeline_perception = PipelinePerception(pipeline, lambda: self.frames.fresh(timeout),
                                                          self.config.tolerance.square_ratio)
        self.robot = PickPlaceClient(self, str(self.get_parameter("pick_place_action").value),
                                     float(self.get_parameter("pick_place_timeout_s").value),
                                     send_object_id=self.oracle is not None, callback_group=self._io)
        self.pub_objects = self.create_publisher(Detection3DArray, TOPIC_OBJECTS, reliable_qos(10))
        self.pub_mask = self.create_publisher(Image, TOPIC_MASK, reliable_qos(10))
        self.pub_latents = self.create_publisher(ObjectLatents, TOPIC_LATENTS, reliable_qos(10))
        self.create_service(SetGoal, C.SERVICE_SET_GOAL, self._on_set_goal, callback_group=self._cmd)
        self.action = ActionServer(self, Rearrange, C.ACTION_REARRANGE, execute_callback=self._execute,
                                   goal_callback=self._on_goal, cancel_callback=lambda _h: CancelResponse.ACCEPT,
                                   callback_group=self._cmd)
        self.stats.set_value("perception", self.perception_name)
        self.stats.set_value("goal", "none")
        self.get_logger().info(f"ready: perception {self.perception_name}, PickPlace on "
                               f"{self.get_parameter('pick_place_action').value}")

    # --- parameters -----------------------------------------------------------------------------
    def _planner_config(self, values: dict[str, object] | None = None) -> PlannerConfig:
        def v(name: str) -> object:
            return values[name] if values and name in values else self.get_parameter(name).value

        return PlannerConfig(
            match=MatchConfig(metric=str(v("match_metric")), max_cost=float(v("match_max_cost")),
                              ambiguity_margin=float(v("match_ambiguity_margin"))),
            tolerance=ToleranceConfig(position_m=float(v("position_tolerance_m")),
                                      yaw_rad=math.radians(float(v("yaw_tolerance_deg"))), check_yaw=bool(v("check_yaw"))),
            max_steps=int(v("max_steps")), max_retries=int(v("max_retries")),
        )

    def _validate(self, params) -> SetParametersResult:  # noqa: ANN001
        fixed = {"perception", "checkpoint", "pick_place_action"}
        changed = {p.name: p.value for p in params}
        if fixed & set(changed):
            return SetParametersResult(successful=False, reason=f"{', '.join(sorted(fixed & set(changed)))} "
                                                                 "can only be set at start")
        try:
            if set(changed) & (set(PARAMETERS) - fixed):
                self.config = self._planner_config(changed)
        except (ConfigError, ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # --- perception -----------------------------------------------------------------------------
    def observe(self) -> Observation:
        obs = self.oracle.observe() if self.oracle is not None else self.pipeline_perception.observe()
        self._publish(obs)
        return obs

    def _publish(self, obs: Observation) -> None:
        if obs.scene is None:
            return
        frame_id = C.FRAME_WORLD
        self.pub_objects.publish(scene_to_detection3d_array(obs.scene, frame_id))
        if obs.scene.instance_mask.size:
            self.pub_mask.publish(mask_to_image(obs.scene.instance_mask, obs.scene.stamp_ns, C.FRAME_CAMERA_OPTICAL))
        try:
            self.pub_latents.publish(scene_to_latents(obs.scene, frame_id=frame_id))
        except InputError:
            pass

    # --- set_goal -------------------------------------------------------------------------------
    def _on_set_goal(self, req: SetGoal.Request, res: SetGoal.Response) -> SetGoal.Response:
        try:
            if req.source == SetGoal.Request.SOURCE_CAMERA:
                obs, source = self.observe(), "camera"
            else:
                if self.oracle is not None:
                    raise InputError("the oracle perception takes goals from the camera only (ground truth is live)")
                if req.source == SetGoal.Request.SOURCE_BAG:
                    stamp = int(req.stamp.sec) * 1_000_000_000 + int(req.stamp.nanosec)
                    frame, source = frame_from_bag(req.bag_path, stamp), f"bag {req.bag_path}"
                elif req.source == SetGoal.Request.SOURCE_FILES:
                    frame = frame_from_files(req.color_path, req.depth_path, req.camera_path, float(req.depth_scale))
                    source = f"files {req.color_path}"
                else:
                    raise InputError(f"unknown goal source {req.source} (0 camera, 1 bag, 2 files)")
                obs = self.pipeline_perception.perceive_frame(frame)
                self._publish(obs)
            goal = goal_from_observation(obs, source)
        except WorkcellError as exc:
            reason = self.stats.rejected(exc)
            self.get_logger().warning(f"set_goal refused: {reason}")
            res.success, res.message = False, str(exc)
            return res
        self.goal = goal
        res.success = True
        res.message = f"goal from {source}: {len(goal.objects)} objects ({', '.join(o.id for o in goal.objects)})"
        res.stamp = ns_to_stamp(obs.stamp_ns)
        res.object_ids = [o.id for o in goal.objects]
        res.poses = [pose_to_msg(o.pose) for o in goal.objects]
        res.sizes = [Vector3(x=float(s[0]), y=float(s[1]), z=float(s[2])) for s in (o.size for o in goal.objects)]
        self.stats.set_value("goal", res.message)
        self.get_logger().info(res.message)
        return res

    # --- rearrange ------------------------------------------------------------------------------
    def _on_goal(self, _goal: Rearrange.Goal) -> GoalResponse:
        if self._busy.locked():
            self.stats.rejected("rearrange goal while another runs")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _robot(self, handle, budget: int):  # noqa: ANN001, ANN202
        def call(request: PickPlaceRequest):  # noqa: ANN202
            fb = Rearrange.Feedback(step=self._step + 1, max_steps=budget, object_id=request.object_id,
                                    phase="moving", message=f"moving {request.object_id}")
            publish_feedback(handle, fb)
            return self.robot(request)

        return call

    def _execute(self, handle) -> Rearrange.Result:  # noqa: ANN001
        result = Rearrange.Result()
        with self._busy:
            if self.goal is None:
                result.success, result.status = False, "no_goal"
                result.message = f"no goal: call {C.SERVICE_SET_GOAL} first"
                handle.abort()
                return result
            cfg = self.config
            if handle.request.max_steps:
                cfg = replace(cfg, max_steps=int(handle.request.max_steps))
            budget = cfg.step_budget(len(self.goal.objects))
            self._step = 0

            def on_step(rec: StepRecord) -> None:
                self._step = rec.step
                ok = rec.outcome is not None and rec.outcome.success
                publish_feedback(handle, Rearrange.Feedback(
                    step=rec.step, max_steps=budget, action=rec.action.kind.value, object_id=rec.object_id,
                    goal_id=rec.goal_id, phase="moved" if ok else "failed", n_placed=rec.n_placed,
                    n_goal=len(self.goal.objects),
                    message=(rec.outcome.message if rec.outcome else "") or rec.action.reason))
                self.get_logger().info(f"step {rec.step}/{budget}: {rec.action.kind.value} {rec.object_id} -> "
                                       f"{rec.goal_id or 'buffer'}: {'ok' if ok else 'FAILED'} "
                                       f"({rec.outcome.message if rec.outcome else ''})")

            ep = Rearranger(self, self._robot(handle, budget), cfg).run(
                self.goal, on_step=on_step, should_stop=lambda: handle.is_cancel_requested)
            self._fill(result, ep, cfg)
        self.stats.set_value("last_rearrange", f"{ep.status}: {ep.message}")
        if ep.status == "cancelled":
            handle.canceled()
        elif result.success:
            handle.succeed()
        else:
            handle.abort()
        return result

    def _fill(self, result: Rearrange.Result, ep: EpisodeResult, cfg: PlannerConfig) -> None:
        goal = self.goal
        result.status, result.message = ep.status, ep.message
        result.success = ep.status == "done"
        result.steps = len(ep.steps)
        result.given_up_ids = list(ep.given_up)
        n = len(goal.objects)
        matched, perr, yerr, placed = [""] * n, [math.nan] * n, [math.nan] * n, [False] * n
        if ep.final is not None and ep.final_match is not None:
            for m in ep.final_match.matches:
                cur, g = ep.final.objects[m.current], goal.objects[m.goal]
                matched[m.goal] = cur.id
                perr[m.goal] = float(np.linalg.norm(cur.xy - g.xy))
                yerr[m.goal] = float(yaw_error(cur, g))
                placed[m.goal] = bool(at_goal(cur, g, cfg.tolerance))
        result.goal_ids = [o.id for o in goal.objects]
        result.matched_ids, result.position_errors, result.yaw_errors, result.placed = matched, perr, yerr, placed


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rearrange_planner`` console script."""
    from workcell.ros.runner import spin_node

    class _Executor:
        def add_node(self, node: Node) -> None:
            self.ex = MultiThreadedExecutor(num_threads=4)
            self.ex.add_node(node)

        def spin(self) -> None:
            self.ex.spin()

    return spin_node(RearrangePlannerNode, argv, executor=_Executor())

