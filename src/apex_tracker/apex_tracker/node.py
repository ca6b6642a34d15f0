"""ROS 2 node `apex_tracker`: colour images in, APEX tracks out (thin glue around ApexPipeline).

A managed (lifecycle) node (workcell.ros.managed): configure loads the checkpoint and applies the inference options,
activate subscribes and publishes, deactivate stops publishing and keeps the model, cleanup frees it; with
``autostart`` (default true) it configures and activates itself at start, as a plain node would.
Subscribes:  /camera/camera/color/image_raw (rgb8 or bgr8, sensor QoS), .../color/camera_info (for markers)
Publishes:   /apex/instance_mask (16UC1, label = track id), /apex/label_info (latched),
             /apex/detections (Detection2DArray, id = track id), /apex/latents (ObjectLatents, z_what),
             /apex/markers (MarkerArray, 2D boxes drawn on a plane 1 m in front of the camera),
             /diagnostics (every state)
Services:    /apex/reset (std_srvs/Trigger): forget tracks (call it on a scene reset)
Parameters:  checkpoint, threads, the topics, time_jump_s, time_jump_back_s, stale_after_s, autostart, and the
             APEX inference options (apex_tracker.config.INFERENCE_FIELDS: readout, readout_size, merge_colour, ...),
             declared at configure, each defaulting to the checkpoint's value and changeable at run time (a value
             the config refuses is rejected); cleanup undeclares them (the next configure reads the new checkpoint's)
The recurrent state and the track ids are reset when the input stamp goes backwards (by more than
``time_jump_back_s``, default 0) or jumps forward by more than ``time_jump_s``, and when the ROS clock jumps.
No frame for ``stale_after_s`` is a "stale input" warning. Frames arriving while the model is busy replace the
pending one (counted as drops). A camera_info whose size is not the image's is rejected (counted) and the markers
use a default pinhole.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from geometry_msgs.msg import Point
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import ColorRGBA
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2DArray, LabelInfo
from visualization_msgs.msg import Marker, MarkerArray
from workcell_msgs.msg import ObjectLatents

from apex_tracker.config import INFERENCE_FIELDS, with_options
from apex_tracker.pipeline import ApexPipeline, make_apex
from workcell.constants import (
    ENCODING_COLOR,
    NS_APEX,
    REL_INSTANCE_MASK,
    REL_LABEL_INFO,
    REL_LATENTS,
    REL_MARKERS,
    TOPIC_APEX_DETECTIONS,
    TOPIC_COLOR_IMAGE,
    TOPIC_COLOR_INFO,
    ns_topic,
)
from workcell.errors import CameraInfoError, ConfigError, InputError
from workcell.numerics import bf16_autocast
from workcell.records import CameraModel, RGBDFrame, SceneEstimate
from workcell.ros.conversions import (
    camera_info_to_model,
    image_to_numpy,
    label_info,
    make_header,
    mask_to_image,
    scene_to_detection2d_array,
    scene_to_latents,
    stamp_to_ns,
)
from workcell.ros.latest_frame import LatestFrameWorker
from workcell.ros.managed import ManagedPerceptionNode
from workcell.ros.params import declare_ranged
from workcell.ros.qos import describe_qos, latched_qos, sensor_qos


def boxes_to_markers(
    scene: SceneEstimate, camera: CameraModel | None, frame_id: str, width: int, height: int
) -> MarkerArray:
    """2D boxes (pixels) as LINE_STRIP markers on the plane z = 1 m of the optical frame, plus id texts."""
    fx = camera.fx if camera else float(width)
    fy = camera.fy if camera else float(width)
    cx0 = camera.cx if camera else width / 2.0
    cy0 = camera.cy if camera else height / 2.0
    header = make_header(frame_id, scene.stamp_ns)
    out = MarkerArray()
    out.markers.append(Marker(header=header, ns="apex", id=0, action=Marker.DELETEALL))
    for k, obj in enumerate(scene.objects):
        if obj.bbox2d is None:
            continue
        cx, cy, w, h = obj.bbox2d
        us = [cx - w / 2, cx + w / 2, cx + w / 2, cx - w / 2, cx - w / 2]
        vs = [cy - h / 2, cy - h / 2, cy + h / 2, cy + h / 2, cy - h / 2]
        hue = (int(obj.id) * 0.618) % 1.0 if obj.id.isdigit() else 0.5
        color = ColorRGBA(r=float(hue), g=float(1 - hue), b=0.8, a=1.0)
        line = Marker(header=header, ns="apex", id=2 * k + 1, type=Marker.LINE_STRIP, action=Marker.ADD)
        line.points = [Point(x=(u - cx0) / fx, y=(v - cy0) / fy, z=1.0) for u, v in zip(us, vs)]
        line.scale.x = 0.005
        line.color = color
        line.pose.orientation.w = 1.0
        text = Marker(header=header, ns="apex", id=2 * k + 2, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD)
        text.pose.position = Point(x=(us[0] - cx0) / fx, y=(vs[0] - cy0) / fy, z=1.0)
        text.pose.orientation.w = 1.0
        text.scale.z = 0.03
        text.color = color
        text.text = obj.id
        out.markers += [line, text]
    return out


class ApexNode(ManagedPerceptionNode):
    """Runs an ApexPipeline on the colour stream. ``pipeline`` may be given (tests); else it is loaded
    from the ``checkpoint`` parameter (empty = the shipped models/apex_cpu/model.pt)."""

    reset_what = "tracks and ids reset"

    def __init__(self, pipeline: ApexPipeline | None = None, **kwargs) -> None:  # noqa: ANN003
        self._model_lock = threading.Lock()  # the worker's inference vs the reset service and option changes
        self._injected = pipeline
        self.pipeline: ApexPipeline | None = None
        self._options_live = False
        super().__init__("apex_tracker", hardware_id="apex_tracker", input_what="colour image", **kwargs)
        P = ParameterDescriptor
        self.declare_parameter("checkpoint", "", P(description="APEX checkpoint (model.pt); empty = shipped model"))
        self.declare_parameter("color_topic", TOPIC_COLOR_IMAGE, P(description="colour image topic (rgb8)"))
        self.declare_parameter("camera_info_topic", TOPIC_COLOR_INFO, P(description="colour CameraInfo (markers only)"))
        self.declare_parameter("namespace", NS_APEX, P(description="output namespace"))
        declare_ranged(self, "threads", 1, "torch threads for inference", 1, 256)
        forward = declare_ranged(
            self,
            "time_jump_s",
            5.0,
            "reset tracks when the stamp jumps forward by more than this (s; above the gap between two processed "
            "frames on a loaded machine); see time_jump_back_s for steps back",
            0.001,
            3600.0,
        )
        self.time_jumps.forward_ns = int(round(forward * 1e9))
        self.add_on_set_parameters_callback(self._on_params)
        self.camera: CameraModel | None = None
        self.last_labels: tuple[int, ...] | None = None
        self.start()

    @property
    def time_jump_resets(self) -> int:
        return self.time_jumps.count

    # --- lifecycle ------------------------------------------------------------------------------
    def _configure(self) -> None:
        ckpt = self.get_parameter("checkpoint").value
        pipeline = (
            self._injected
            if self._injected is not None
            else make_apex(ckpt or None, threads=int(self.get_parameter("threads").value))
        )
        self.pipeline = pipeline
        self.stats.set_value("pipeline", "apex")
        self._declare_inference_options()
        # what the model's convolutions compute in: bf16 only where this CPU runs it natively (workcell.numerics)
        self.stats.set_value("arithmetic", "bf16" if bf16_autocast(pipeline.cfg.bf16, "cpu") else "fp32")
        ns = str(self.get_parameter("namespace").value)
        qos = sensor_qos()

        self.pub_mask = self.add_output(Image, ns_topic(ns, REL_INSTANCE_MASK), qos)
        self.pub_labels = self.add_output(LabelInfo, ns_topic(ns, REL_LABEL_INFO), latched_qos())
        self.pub_det = self.add_output(
            Detection2DArray, TOPIC_APEX_DETECTIONS if ns == NS_APEX else ns_topic(ns, "detections"), qos
        )
        self.pub_lat = self.add_output(ObjectLatents, ns_topic(ns, REL_LATENTS), qos)
        self.pub_markers = self.add_output(MarkerArray, ns_topic(ns, REL_MARKERS), qos)
        self.add_service(Trigger, ns_topic(ns, "reset"), self._on_reset)
        self.worker = LatestFrameWorker(
            self._process_locked, self.stats, self.get_logger(), name="apex_worker", what="APEX"
        )
        self.last_labels = None
        self._ns = ns

    def _activate(self) -> None:
        qos = sensor_qos()
        color_topic = str(self.get_parameter("color_topic").value)
        info_topic = str(self.get_parameter("camera_info_topic").value)
        self.add_input(Image, color_topic, self._on_image, qos)
        self.add_input(CameraInfo, info_topic, self._on_info, qos)
        self.last_labels = None
        self.worker.start()
        self.get_logger().info(f"apex_tracker: {color_topic} [{describe_qos(qos)}] -> {self._ns}/*")

    def _cleanup(self) -> None:
        super()._cleanup()
        self._options_live = False
        for key in INFERENCE_FIELDS:  # the next configure declares them again from its checkpoint
            if self.has_parameter(key):
                self.undeclare_parameter(key)
        with self._model_lock:
            self.pipeline = None
        self.camera = None

    # --- parameters / services ------------------------------------------------------------------
    def _declare_inference_options(self) -> None:
        """One parameter per inference option, its default the checkpoint's value; the values given at start
        (``-p``, a parameter file) are applied together (ConfigError on a value the config refuses)."""
        cfg = self.pipeline.cfg
        for key in INFERENCE_FIELDS:
            if not self.has_parameter(key):
                self.declare_parameter(
                    key,
                    getattr(cfg, key),
                    ParameterDescriptor(
                        description=f"APEX inference option {key} (apex_tracker.config.ApexConfig); default: the checkpoint's",
                        dynamic_typing=True,
                    ),
                )
        self.pipeline.configure(**{k: self.get_parameter(k).value for k in INFERENCE_FIELDS})
        self._options_live = True  # from now on a parameter change reconfigures the pipeline

    def _on_params(self, params) -> SetParametersResult:  # noqa: ANN001
        options = {p.name: p.value for p in params if p.name in INFERENCE_FIELDS}
        live = bool(options) and self._options_live and self.pipeline is not None
        if live:
            try:
                with_options(self.pipeline.cfg, options)  # checked here, applied below once the whole change passes
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        for p in params:
            if p.name in ("checkpoint", "color_topic", "camera_info_topic", "namespace") and self.pipeline is not None:
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name} is read-only while the node is configured (cleanup, set it, configure again)",
                )
        for p in params:
            if p.name == "time_jump_s":
                self.time_jumps.forward_ns = int(round(float(p.value) * 1e9))
        if live:
            with self._model_lock:  # not while the worker runs a frame
                self.pipeline.configure(**options)
            self.get_logger().info(f"inference options set: {options}")
        return SetParametersResult(successful=True)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._model_lock:
            if self.pipeline is not None:
                self.pipeline.reset()
            self.time_jumps.forget()
        response.success = True
        response.message = "APEX tracks reset"
        self.get_logger().info("reset requested: tracks cleared")
        return response

    def _on_info(self, msg: CameraInfo) -> None:
        try:
            self.camera = camera_info_to_model(msg)
        except InputError as exc:
            self.get_logger().warning(f"camera_info rejected: {self.stats.rejected(exc)}", throttle_duration_sec=5.0)

    # --- frames ------------------------------------------------------------------------------
    def _on_image(self, msg: Image) -> None:
        self.stats.frame_in()
        self.input_arrived()
        worker = self.worker
        if worker is not None:
            worker.submit(msg)  # a frame still waiting for the worker is replaced (a drop)

    def _process_locked(self, msg: Image) -> None:
        with self._model_lock:  # the worker's inference vs the reset service
            if self.pipeline is not None:
                self._process(msg)

    def _process(self, msg: Image) -> None:
        t0 = time.monotonic()
        rgb = image_to_numpy(msg, expected_encodings=(ENCODING_COLOR, "bgr8"))
        if msg.encoding == "bgr8":
            rgb = np.ascontiguousarray(rgb[:, :, ::-1])
        stamp = stamp_to_ns(msg.header.stamp)
        if self.take_time_jump(stamp) is not None:
            self.pipeline.reset()
            self.last_labels = None
        h, w = rgb.shape[:2]
        cam = self.camera
        if cam is not None and (cam.width, cam.height) != (w, h):
            text = self.stats.rejected(
                CameraInfoError(f"camera_info is {cam.width}x{cam.height} but the image is {w}x{h}")
            )
            self.get_logger().warning(f"{text}: markers use a default pinhole", throttle_duration_sec=5.0)
            cam = None
        cam = cam or CameraModel(w, h, np.array([[w, 0, w / 2], [0, w, h / 2], [0, 0, 1.0]]))
        frame = RGBDFrame(rgb=rgb, depth=np.zeros((h, w), np.float32), camera=cam, T_world_camera=None, stamp_ns=stamp)
        scene = self.pipeline.process(frame)
        fid = msg.header.frame_id
        self.pub_mask.publish(mask_to_image(scene.instance_mask, stamp, fid))
        labels = tuple(o.mask_id for o in scene.objects)
        if labels != self.last_labels:
            self.pub_labels.publish(label_info({o.mask_id: f"track_{o.id}" for o in scene.objects}, stamp, fid))
            self.last_labels = labels
        self.pub_det.publish(scene_to_detection2d_array(scene, fid, stamp))
        self.pub_lat.publish(scene_to_latents(scene, stamp, fid))
        self.pub_markers.publish(boxes_to_markers(scene, cam, fid, w, h))
        self.stats.set_value("tracks", len(scene.objects))
        self.stats.frame_out(latency_s=time.monotonic() - t0)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``apex_tracker`` console script."""
    from workcell.ros.runner import spin_node

    return spin_node(ApexNode, argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
