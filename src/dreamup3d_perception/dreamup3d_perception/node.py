"""ROS 2 node `dreamup3d_perception`: RGB-D frames in, objects (masks, boxes in world, latents) out.

Subscribes (sensor QoS): colour image (rgb8), aligned depth (16UC1 mm), aligned-depth camera_info,
/tf and /tf_static (world <- camera optical frame, own TF buffer: tf2_ros is not in the wheels).
Colour and depth are paired by exact stamp; the latest camera_info is used (none yet = rejected frame).
Publishes: /perception/instance_mask (16UC1, header of the colour image), /perception/label_info
(latched), /perception/objects (Detection3DArray, minimum-volume boxes in `world`, id = stable id),
/perception/latents (ObjectLatents z_k), /perception/markers, /tf (object_<id>), /diagnostics.
Only the latest frame is processed (a worker thread; frames arriving while busy replace the pending
one and are counted as drops). Bad input is logged, counted on /diagnostics, and the node keeps running.
Services: /perception/reset (std_srvs/Trigger): forget the object ids and IC-SBP seeds of earlier
frames (call it on a scene reset). Only camera_frame and tf_timeout_s may change after start.
"""

from __future__ import annotations

import threading
import time

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from vision_msgs.msg import Detection3DArray, LabelInfo
from visualization_msgs.msg import MarkerArray
from workcell_msgs.msg import ObjectLatents

from workcell.constants import (
    FRAME_WORLD,
    NS_PERCEPTION,
    REL_INSTANCE_MASK,
    REL_LABEL_INFO,
    REL_LATENTS,
    REL_MARKERS,
    TOPIC_COLOR_IMAGE,
    TOPIC_DEPTH_IMAGE,
    TOPIC_PERCEPTION_OBJECTS,
    TOPIC_RGBD_INFO,
    TOPIC_TF,
    ns_topic,
)
from workcell.errors import CameraInfoError, InputError, WorkcellError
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
from workcell.ros.diagnostics import NodeStats, attach_diagnostics
from workcell.ros.latest_frame import LatestFrameWorker
from workcell.ros.qos import describe_qos, latched_qos, reliable_qos, sensor_qos
from workcell.ros.sync import StampSynchronizer
from workcell.ros.tf_buffer import TfBuffer, TfListener

# parameters that take effect at start only (changing them later is refused, not silently ignored)
READ_ONLY = ("checkpoint", "mode", "n_points", "k_slots", "world_frame", "color_topic", "depth_topic",
             "camera_info_topic", "namespace", "input_reliable", "publish_tf", "threads")


class PerceptionNode(Node):
    """Runs the DreamUp3D (or ObPose) pipeline on the camera stream. ``pipeline`` may be injected (tests)."""

    def __init__(self, pipeline=None, **kwargs) -> None:  # noqa: ANN001, ANN003
        self._model_lock = threading.Lock()  # the worker's inference vs the reset service
        super().__init__("dreamup3d_perception", **kwargs)
        P = ParameterDescriptor
        self.declare_parameter("checkpoint", "", P(description="model.pt or its directory; empty = models/dreamup3d_cpu"))
        self.declare_parameter("mode", "dreamup3d", P(description="dreamup3d (shape completion) or obpose (observed points only)"))
        self.declare_parameter("n_points", 0, P(description="points fed to the network (0 = the checkpoint's N)"))
        self.declare_parameter("k_slots", 0, P(description="IC-SBP object slots K (0 = the checkpoint's)"))
        self.declare_parameter("world_frame", FRAME_WORLD, P(description="frame of the output boxes"))
        self.declare_parameter("camera_frame", "", P(description="optical frame override (empty = the image header's)"))
        self.declare_parameter("color_topic", TOPIC_COLOR_IMAGE, P(description="colour image (rgb8)"))
        self.declare_parameter("depth_topic", TOPIC_DEPTH_IMAGE, P(description="aligned depth (16UC1 mm)"))
        self.declare_parameter("camera_info_topic", TOPIC_RGBD_INFO, P(description="aligned-depth camera_info"))
        self.declare_parameter("namespace", NS_PERCEPTION, P(description="output namespace"))
        self.declare_parameter("input_reliable", False, P(description="subscribe the camera reliable (default best effort = sensor QoS)"))
        self.declare_parameter("publish_tf", True, P(description="publish object_<id> frames on /tf"))
        self.declare_parameter("threads", 1, P(description="torch threads for inference (>= 1)"))
        self.declare_parameter("tf_timeout_s", 0.5, P(description="largest stamp difference of a usable world <- camera transform"))
        self.add_on_set_parameters_callback(self._on_params)
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        self.stats = NodeStats(name=self.get_fully_qualified_name(), hardware_id="dreamup3d_perception")
        mode = str(gp("mode"))
        self.stats.set_value("pipeline", mode)
        if pipeline is None:
            from dreamup3d_perception.pipeline import make_dreamup3d, make_obpose

            if mode not in ("dreamup3d", "obpose"):
                raise InputError(f"mode must be dreamup3d or obpose, got {mode!r}")
            factory = make_dreamup3d if mode == "dreamup3d" else make_obpose
            pipeline = factory(checkpoint=str(gp("checkpoint")) or None, n_points=int(gp("n_points")) or None,
                               n_slots=int(gp("k_slots")) or None, threads=int(gp("threads")))
        self.pipeline = pipeline
        self.world = str(gp("world_frame"))
        ns = str(gp("namespace"))
        out_qos = sensor_qos()
        in_qos = reliable_qos(5) if bool(gp("input_reliable")) else sensor_qos()
        self.pub_mask = self.create_publisher(Image, ns_topic(ns, REL_INSTANCE_MASK), out_qos)
        self.pub_labels = self.create_publisher(LabelInfo, ns_topic(ns, REL_LABEL_INFO), latched_qos())
        obj_topic = TOPIC_PERCEPTION_OBJECTS if ns == NS_PERCEPTION else ns_topic(ns, "objects")
        self.pub_obj = self.create_publisher(Detection3DArray, obj_topic, out_qos)
        self.pub_lat = self.create_publisher(ObjectLatents, ns_topic(ns, REL_LATENTS), out_qos)
        self.pub_markers = self.create_publisher(MarkerArray, ns_topic(ns, REL_MARKERS), out_qos)
        self.pub_tf = self.create_publisher(TFMessage, TOPIC_TF, reliable_qos(100)) if bool(gp("publish_tf")) else None
        self.tf = TfBuffer(cache_s=10.0)
        self.tf_listener = TfListener(self, self.tf)
        self.info: CameraInfo | None = None
        self.sync = StampSynchronizer(2, self._on_pair, queue_size=5)
        color_topic, depth_topic = str(gp("color_topic")), str(gp("depth_topic"))
        self.create_subscription(Image, color_topic, lambda m: self._on_msg(0, m), in_qos)
        self.create_subscription(Image, depth_topic, lambda m: self._on_msg(1, m), in_qos)
        self.create_subscription(CameraInfo, str(gp("camera_info_topic")), self._on_info, in_qos)
        self.create_service(Trigger, ns_topic(ns, "reset"), self._on_reset)
        attach_diagnostics(self, self.stats)
        self._sync_dropped = 0
        self.last_labels: tuple[int, ...] | None = None
        self.worker: LatestFrameWorker[tuple[Image, Image, CameraInfo | None]] = LatestFrameWorker(
            lambda item: self._process(*item), self.stats, self.get_logger(), name="dreamup3d_worker", what="dreamup3d")
        self.worker.start()
        self.get_logger().info(f"dreamup3d_perception[{mode}]: {color_topic} + {depth_topic} [{describe_qos(in_qos)}] -> {ns}/*")

    def _on_params(self, params) -> SetParametersResult:  # noqa: ANN001
        for p in params:
            if p.name == "threads" and int(p.value) < 1:
                return SetParametersResult(successful=False, reason="threads must be >= 1")
            if p.name == "mode" and str(p.value) not in ("dreamup3d", "obpose"):
                return SetParametersResult(successful=False, reason="mode must be dreamup3d or obpose")
            if p.name in ("n_points", "k_slots") and int(p.value) < 0:
                return SetParametersResult(successful=False, reason=f"{p.name} must be >= 0")
            if p.name == "tf_timeout_s" and float(p.value) <= 0:
                return SetParametersResult(successful=False, reason="tf_timeout_s must be > 0")
            if hasattr(self, "pipeline") and p.name in READ_ONLY:
                return SetParametersResult(successful=False, reason=f"{p.name} is read-only after start")
        return SetParametersResult(successful=True)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Forget the object ids and IC-SBP seeds of earlier frames (call it on a scene reset)."""
        with self._model_lock:
            self.pipeline.reset()
            self.last_labels = None
        response.success = True
        response.message = "dreamup3d object ids and seeds reset"
        self.get_logger().info("reset requested: object ids and seeds cleared")
        return response

    # --- input ------------------------------------------------------------------------------------
    def _on_info(self, msg: CameraInfo) -> None:
        self.info = msg

    def _on_msg(self, index: int, msg: Image) -> None:
        if index == 0:
            self.stats.frame_in()
        self.sync.add_msg(index, msg)
        if self.sync.dropped > self._sync_dropped:  # unpaired colour/depth evicted
            self.stats.drop(self.sync.dropped - self._sync_dropped)
            self._sync_dropped = self.sync.dropped

    def _on_pair(self, color: Image, depth: Image) -> None:
        self.worker.submit((color, depth, self.info))  # a pair still waiting for the worker is replaced (a drop)

    def _process(self, color: Image, depth: Image, info: CameraInfo | None) -> None:
        t0 = time.monotonic()
        if info is None:
            raise CameraInfoError("no camera_info received yet")
        camera_info_to_model(info)  # validates K
        stamp = stamp_to_ns(color.header.stamp)
        cam_frame = str(self.get_parameter("camera_frame").value) or color.header.frame_id
        tol = int(float(self.get_parameter("tf_timeout_s").value) * 1e9)
        try:
            T_wc = self.tf.lookup(self.world, cam_frame, stamp, tolerance_ns=tol)
        except WorkcellError as exc:
            raise InputError(f"no transform {self.world} <- {cam_frame}: {exc}") from exc
        frame = rgbd_from_msgs(color, depth, info, T_world_camera=T_wc)
        with self._model_lock:
            scene = self.pipeline.process(frame)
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

    def destroy_node(self) -> None:
        self.worker.stop()
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``dreamup3d_perception`` console script."""
    from workcell.ros.runner import spin_node

    return spin_node(PerceptionNode, argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
