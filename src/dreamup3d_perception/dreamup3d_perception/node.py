"""ROS 2 node `dreamup3d_perception`: RGB-D frames in, objects (masks, boxes in world, latents) out.

A managed (lifecycle) node (workcell.ros.managed): configure validates the parameters and loads the checkpoint,
activate subscribes and publishes, deactivate stops publishing and keeps the model, cleanup frees it; with
``autostart`` (default true) it configures and activates itself at start, as a plain node would.
Subscribes (sensor QoS): colour image (rgb8), aligned depth (16UC1 mm), aligned-depth camera_info,
/tf and /tf_static (world <- camera optical frame, own TF buffer: tf2_ros is not in the wheels).
Colour and depth are paired by exact stamp; the latest camera_info is used (none yet = rejected frame).
Self-filter (a checkpoint whose preset has ``preprocess.robot_margin_m`` > 0, and ``self_filter`` true): also
subscribes /joint_states (reliable, depth 10); each frame takes the robot's joint positions from the joint states
nearest its stamp (within ``joint_state_tolerance_s``; the arm and the gripper may come in separate messages,
workcell.ros.joint_states) and world <- panda_link0 from TF as ``frame.robot``, so that the robot's own points are
not input. A frame without a usable joint state (none yet, too far in time, a joint missing) is processed without
it, counted as "frames without joint state" on /diagnostics and logged (at most every 10 s).
Publishes: /perception/instance_mask (16UC1, header of the colour image), /perception/label_info
(latched), /perception/objects (Detection3DArray, minimum-volume boxes in `world`, id = stable id),
/perception/latents (ObjectLatents z_k), /perception/markers, /tf (object_<id>), /diagnostics (every state).
Only the latest frame is processed (a worker thread; frames arriving while busy replace the pending
one and are counted as drops). Bad input is logged, counted on /diagnostics, and the node keeps running;
no RGB-D pair for ``stale_after_s`` is a "stale input" warning; a frame stamp that goes back (or a jump of
the ROS clock) resets the object ids and seeds, as the reset service does.
Services: /perception/reset (std_srvs/Trigger): forget the object ids and IC-SBP seeds of earlier
frames (call it on a scene reset). The start-only parameters (READ_ONLY) may change only while unconfigured.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from vision_msgs.msg import Detection3DArray, LabelInfo
from visualization_msgs.msg import MarkerArray
from workcell_msgs.msg import ObjectLatents

from workcell.constants import (
    FRAME_ROBOT_BASE,
    FRAME_WORLD,
    NS_PERCEPTION,
    REL_INSTANCE_MASK,
    REL_LABEL_INFO,
    REL_LATENTS,
    REL_MARKERS,
    TOPIC_COLOR_IMAGE,
    TOPIC_DEPTH_IMAGE,
    TOPIC_JOINT_STATES,
    TOPIC_PERCEPTION_OBJECTS,
    TOPIC_RGBD_INFO,
    TOPIC_TF,
    ns_topic,
)
from workcell.errors import CameraInfoError, ConfigError, InputError, WorkcellError
from workcell.records import RGBDFrame
from workcell.ros.conversions import (
    camera_info_to_model,
    label_info,
    mask_to_image,
    rgbd_from_msgs,
    scene_to_detection3d_array,
    scene_to_latents,
    scene_to_markers,
    scene_to_tf,
    stamp_to_ns,
)
from workcell.ros.joint_states import JointStateHistory, JointStateWindow
from workcell.ros.latest_frame import LatestFrameWorker
from workcell.ros.managed import ManagedPerceptionNode
from workcell.ros.params import declare_ranged
from workcell.ros.qos import describe_qos, latched_qos, reliable_qos, sensor_qos
from workcell.ros.sync import StampSynchronizer
from workcell.ros.tf_buffer import TfBuffer, TfListener

MODES = ("dreamup3d", "obpose")
JOINT_STATES_KEPT = 1000  # the newest /joint_states messages a frame's nearest one is taken from (1 s at 1 kHz)
NO_JOINT_STATE = "frames without joint state"
# parameters read by configure: changing them while configured is refused (cleanup, set, configure again)
READ_ONLY = (
    "checkpoint",
    "mode",
    "n_points",
    "k_slots",
    "world_frame",
    "color_topic",
    "depth_topic",
    "camera_info_topic",
    "namespace",
    "input_reliable",
    "publish_tf",
    "threads",
    "self_filter",
    "joint_state_topic",
)


class PerceptionNode(ManagedPerceptionNode):
    """Runs the DreamUp3D (or ObPose) pipeline on the camera stream. ``pipeline`` may be injected (tests)."""

    reset_what = "object ids and seeds reset"

    def __init__(self, pipeline=None, **kwargs) -> None:  # noqa: ANN001, ANN003
        self._model_lock = threading.Lock()  # the worker's inference vs the reset service
        self._injected = pipeline
        self.pipeline = None
        self.tf_listener: TfListener | None = None
        super().__init__("dreamup3d_perception", hardware_id="dreamup3d_perception", input_what="RGB-D frame", **kwargs)
        P = ParameterDescriptor
        self.declare_parameter(
            "checkpoint", "", P(description="model.pt or its directory; empty = models/dreamup3d_cpu")
        )
        self.declare_parameter(
            "mode",
            "dreamup3d",
            P(
                description="dreamup3d (shape completion) or obpose (observed points only)",
                additional_constraints="one of: dreamup3d, obpose",
            ),
        )
        declare_ranged(self, "n_points", 0, "points fed to the network (0 = the checkpoint's N)", 0, 1_000_000)
        declare_ranged(self, "k_slots", 0, "IC-SBP object slots K (0 = the checkpoint's)", 0, 256)
        self.declare_parameter("world_frame", FRAME_WORLD, P(description="frame of the output boxes"))
        self.declare_parameter("camera_frame", "", P(description="optical frame override (empty = the image header's)"))
        self.declare_parameter("color_topic", TOPIC_COLOR_IMAGE, P(description="colour image (rgb8)"))
        self.declare_parameter("depth_topic", TOPIC_DEPTH_IMAGE, P(description="aligned depth (16UC1 mm)"))
        self.declare_parameter("camera_info_topic", TOPIC_RGBD_INFO, P(description="aligned-depth camera_info"))
        self.declare_parameter("namespace", NS_PERCEPTION, P(description="output namespace"))
        self.declare_parameter(
            "input_reliable", False, P(description="subscribe the camera reliable (default best effort = sensor QoS)")
        )
        self.declare_parameter("publish_tf", True, P(description="publish object_<id> frames on /tf"))
        declare_ranged(self, "threads", 1, "torch threads for inference", 1, 256)
        declare_ranged(
            self, "tf_timeout_s", 0.5, "largest stamp difference of a usable world <- camera transform (s)", 0.001, 60.0
        )
        self.declare_parameter(
            "self_filter",
            True,
            P(
                description="leave the robot's own points out of the input, posed by /joint_states and "
                "world <- panda_link0 (checkpoints whose preset has preprocess.robot_margin_m > 0)"
            ),
        )
        self.declare_parameter("joint_state_topic", TOPIC_JOINT_STATES, P(description="the robot's joint states"))
        declare_ranged(
            self,
            "joint_state_tolerance_s",
            0.1,
            "largest stamp difference of a frame's joint state (s); none closer = the frame without the self-filter",
            0.001,
            60.0,
        )
        self.add_on_set_parameters_callback(self._on_params)
        self.info: CameraInfo | None = None
        self._sync_dropped = 0
        self.last_labels: tuple[int, ...] | None = None
        self._joint_lock = threading.Lock()
        self._joint_states = JointStateHistory(maxlen=JOINT_STATES_KEPT)
        self.self_filter = False
        self.start()

    def _on_params(self, params) -> SetParametersResult:  # noqa: ANN001
        for p in params:
            if p.name == "mode" and str(p.value) not in MODES:
                return SetParametersResult(successful=False, reason="mode must be dreamup3d or obpose")
            if self.pipeline is not None and p.name in READ_ONLY:
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name} is read-only while the node is configured (cleanup, set it, configure again)",
                )
        return SetParametersResult(successful=True)

    # --- lifecycle -----------------------------------------------------------------------------------
    def _configure(self) -> None:
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        mode = str(gp("mode"))
        if mode not in MODES:
            raise ConfigError(f"mode must be dreamup3d or obpose, got {mode!r}")
        pipeline = self._injected
        if pipeline is None:
            from dreamup3d_perception.pipeline import make_dreamup3d, make_obpose

            factory = make_dreamup3d if mode == "dreamup3d" else make_obpose
            pipeline = factory(
                checkpoint=str(gp("checkpoint")) or None,
                n_points=int(gp("n_points")) or None,
                n_slots=int(gp("k_slots")) or None,
                threads=int(gp("threads")),
            )
        self.stats.set_value("pipeline", mode)
        margin = robot_margin_m(pipeline)
        self.self_filter = bool(gp("self_filter")) and margin > 0
        if self.self_filter:
            self.stats.set_value("self filter", f"on (robot_margin_m {margin:g})")
        else:
            why = "self_filter is false" if margin > 0 else "the model's preset has no robot_margin_m"
            self.stats.set_value("self filter", f"off ({why})")
        self._with_joints = self._without_joints = 0
        self.stats.set_value("frames with joint state", 0)
        self.stats.set_value(NO_JOINT_STATE, 0)
        self.world = str(gp("world_frame"))
        ns = str(gp("namespace"))
        out_qos = sensor_qos()

        self.pub_mask = self.add_output(Image, ns_topic(ns, REL_INSTANCE_MASK), out_qos)
        self.pub_labels = self.add_output(LabelInfo, ns_topic(ns, REL_LABEL_INFO), latched_qos())
        self.pub_obj = self.add_output(
            Detection3DArray, TOPIC_PERCEPTION_OBJECTS if ns == NS_PERCEPTION else ns_topic(ns, "objects"), out_qos
        )
        self.pub_lat = self.add_output(ObjectLatents, ns_topic(ns, REL_LATENTS), out_qos)
        self.pub_markers = self.add_output(MarkerArray, ns_topic(ns, REL_MARKERS), out_qos)
        self.pub_tf = self.add_output(TFMessage, TOPIC_TF, reliable_qos(100)) if bool(gp("publish_tf")) else None
        self.tf = TfBuffer(cache_s=10.0)
        self.tf_listener = TfListener(self, self.tf)
        self.add_service(Trigger, ns_topic(ns, "reset"), self._on_reset)
        self.sync = StampSynchronizer(2, self._on_pair, queue_size=5)
        self._sync_dropped = 0
        self.last_labels = None
        self.worker = LatestFrameWorker(
            lambda item: self._process(*item), self.stats, self.get_logger(), name="dreamup3d_worker", what="dreamup3d"
        )
        self.pipeline = pipeline
        self._ns = ns

    def _activate(self) -> None:
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        reliable = bool(gp("input_reliable"))
        in_qos = reliable_qos(5) if reliable else sensor_qos()
        hint = "set input_reliable:=false to read a best-effort camera" if reliable else ""
        color_topic, depth_topic, info_topic = (
            str(gp("color_topic")),
            str(gp("depth_topic")),
            str(gp("camera_info_topic")),
        )

        self.add_input(Image, color_topic, lambda m: self._on_msg(0, m), in_qos, hint)
        self.add_input(Image, depth_topic, lambda m: self._on_msg(1, m), in_qos, hint)
        self.add_input(CameraInfo, info_topic, self._on_info, in_qos, hint)
        joints = ""
        if self.self_filter:
            joint_qos = reliable_qos(10)
            self.add_input(JointState, str(gp("joint_state_topic")), self._on_joint_state, joint_qos)
            joints = f", self-filter from {gp('joint_state_topic')} [{describe_qos(joint_qos)}]"
        self.last_labels = None  # label_info again for the first frame after activation
        self.worker.start()
        self.get_logger().info(
            f"dreamup3d_perception[{gp('mode')}]: {color_topic} + {depth_topic} "
            f"[{describe_qos(in_qos)}]{joints} -> {self._ns}/*"
        )

    def _deactivate(self) -> None:
        super()._deactivate()
        with self._joint_lock:
            self._joint_states.clear()

    def _cleanup(self) -> None:
        super()._cleanup()
        if self.tf_listener is not None:
            self.tf_listener.destroy()
            self.tf_listener = None
        with self._model_lock:
            self.pipeline = None
        self.info = None

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Forget the object ids and IC-SBP seeds of earlier frames (call it on a scene reset)."""
        with self._model_lock:
            if self.pipeline is not None:
                self.pipeline.reset()
            self.last_labels = None
            self.time_jumps.forget()
        response.success = True
        response.message = "dreamup3d object ids and seeds reset"
        self.get_logger().info("reset requested: object ids and seeds cleared")
        return response

    # --- input ------------------------------------------------------------------------------------
    def _on_info(self, msg: CameraInfo) -> None:
        self.info = msg

    def _on_joint_state(self, msg: JointState) -> None:
        with self._joint_lock:
            self._joint_states.add_message(msg)

    def _joint_window(self, stamp_ns: int) -> JointStateWindow:
        """The received joint states within ``joint_state_tolerance_s`` of ``stamp_ns``, nearest first."""
        tol = int(float(self.get_parameter("joint_state_tolerance_s").value) * 1e9)
        with self._joint_lock:
            return self._joint_states.window(stamp_ns, tol)

    def _on_msg(self, index: int, msg: Image) -> None:
        if index == 0:
            self.stats.frame_in()
        self.sync.add_msg(index, msg)
        if self.sync.dropped > self._sync_dropped:  # unpaired colour/depth evicted
            self.stats.drop(self.sync.dropped - self._sync_dropped)
            self._sync_dropped = self.sync.dropped

    def _on_pair(self, color: Image, depth: Image) -> None:
        self.input_arrived()
        worker = self.worker
        if worker is not None:
            # the joint state is chosen now, while the ones around the frame's stamp are still kept
            joints = self._joint_window(stamp_to_ns(color.header.stamp)) if self.self_filter else None
            worker.submit((color, depth, self.info, joints))  # a pair still waiting for the worker is replaced (a drop)

    def _with_robot(self, frame: RGBDFrame, joints: JointStateWindow) -> RGBDFrame:
        """``frame`` with the robot's state at its stamp, or ``frame`` as it is (counted and logged) where there is
        no usable one."""
        stamp = frame.stamp_ns
        robot, why = None, joints.problem(str(self.get_parameter("joint_state_topic").value))
        if joints.messages:
            tf_tol = int(float(self.get_parameter("tf_timeout_s").value) * 1e9)
            try:
                T_wb = self.tf.lookup(self.world, FRAME_ROBOT_BASE, stamp, tolerance_ns=tf_tol)
            except WorkcellError as exc:
                why = f"no transform {self.world} <- {FRAME_ROBOT_BASE}: {exc}"
            else:
                robot = joints.robot_state(T_wb)
        if robot is not None:
            self._with_joints += 1
            self.stats.set_value("frames with joint state", self._with_joints)
            return replace(frame, robot=robot)
        self._without_joints += 1
        self.stats.set_value(NO_JOINT_STATE, self._without_joints)
        self.stats.set_value("last joint state problem", why)
        self.get_logger().warning(
            f"frame processed without the robot's joint state (its points are not filtered out): {why}",
            throttle_duration_sec=10.0,
        )
        return frame

    def _process(self, color: Image, depth: Image, info: CameraInfo | None, joints: JointStateWindow | None) -> None:
        t0 = time.monotonic()
        if info is None:
            raise CameraInfoError(f"no camera_info received on {self.get_parameter('camera_info_topic').value} yet")
        camera_info_to_model(info)  # validates K
        stamp = stamp_to_ns(color.header.stamp)
        cam_frame = str(self.get_parameter("camera_frame").value) or color.header.frame_id
        tol = int(float(self.get_parameter("tf_timeout_s").value) * 1e9)
        try:
            T_wc = self.tf.lookup(self.world, cam_frame, stamp, tolerance_ns=tol)
        except WorkcellError as exc:
            raise InputError(f"no transform {self.world} <- {cam_frame}: {exc}") from exc
        frame = rgbd_from_msgs(color, depth, info, T_world_camera=T_wc)
        if self.self_filter:
            frame = self._with_robot(frame, joints)
        with self._model_lock:
            pipeline = self.pipeline
            if pipeline is None:
                return
            if self.take_time_jump(stamp) is not None:
                pipeline.reset()
                self.last_labels = None
            scene = pipeline.process(frame)
        fid = color.header.frame_id
        self.pub_mask.publish(mask_to_image(scene.instance_mask, stamp, fid))
        labels = tuple(o.mask_id for o in scene.objects)
        if labels != self.last_labels:
            self.pub_labels.publish(label_info({o.mask_id: f"object_{o.id}" for o in scene.objects}, stamp, fid))
            self.last_labels = labels
        self.pub_obj.publish(scene_to_detection3d_array(scene, self.world, stamp))
        self.pub_lat.publish(scene_to_latents(scene, stamp, self.world))
        self.pub_markers.publish(scene_to_markers(scene, self.world, stamp))
        if self.pub_tf is not None and scene.objects:
            self.pub_tf.publish(scene_to_tf(scene, self.world, stamp))
        self.stats.set_value("objects", len(scene.objects))
        for k, v in scene.timings.items():
            self.stats.set_value(f"time {k} (s)", round(v, 4))
        self.stats.frame_out(latency_s=time.monotonic() - t0)


def robot_margin_m(pipeline: object) -> float:
    """The self-filter margin of a pipeline's model preset (``preprocess.robot_margin_m``; 0 for a pipeline
    without one)."""
    preprocess = getattr(getattr(getattr(pipeline, "model", None), "cfg", None), "preprocess", None)
    return float(getattr(preprocess, "robot_margin_m", 0.0) or 0.0)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``dreamup3d_perception`` console script."""
    from workcell.ros.runner import spin_node

    return spin_node(PerceptionNode, argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
