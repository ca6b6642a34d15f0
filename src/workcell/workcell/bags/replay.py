"""Offline replay: run a perception pipeline over a bag's frames, in-process, without DDS.

Reads colour, aligned depth and the aligned depth's camera_info (realsense-ros topic names from
workcell.constants, the same defaults as the nodes, so bags from a real RealSense work too) and TF (``world`` ->
camera optical frame composed from /tf_static and /tf), pairs colour and depth by
header stamp, builds RGBDFrames, runs ``workcell.pipelines.make_pipeline(name)`` and
writes a new bag: every original message (bytes and log times unchanged) plus the
perception outputs of the contract, under the pipeline's namespace (/apex for apex,
/perception otherwise), stamped with the input stamps and logged at the input frame's
log time:

- ``<ns>/instance_mask`` (Image 16UC1, header copied from the colour image),
- ``/perception/objects`` (Detection3DArray; world frame) or ``/apex/detections``
  (Detection2DArray), ``<ns>/latents`` (ObjectLatents), ``<ns>/markers`` (MarkerArray),
  ``<ns>/label_info`` (LabelInfo, transient local), object frames ``object_<id>`` on /tf.

Where the bag has /joint_states and the robot's base on TF (``world`` <- panda_link0), each frame carries the
robot's state (``frame.robot``: the joint state nearest its stamp, within ``joint_state_tolerance_ns``), as the
node gives it, so that a pipeline with a self-filter leaves the robot's own points out; frames with and without
one are counted in the report's notes.

Messages already in the input on the output topics (other than /tf) are not copied: the
replay replaces them. Deterministic: numpy, random (and torch where loaded) are seeded
and the pipeline is reset first, so the same bag and seed give byte-identical messages.
rclpy is used only for (de)serialisation; nothing is published.
"""

from __future__ import annotations

import os
import random
import shutil
import sys
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from workcell.bags.canonical import CdrCanonicaliser
from workcell.bags.frames import AssembledFrame, FrameAssembler, FrameConfig
from workcell.bags.msgdefs import MessageDefinition
from workcell.bags.qos_yaml import latched_qos_dict, make_qos, sensor_qos_dict
from workcell.bags.reader import BagReader
from workcell.bags.writer import BagWriter, BagWriterConfig, TopicInfo
from workcell.constants import (
    FRAME_ROBOT_BASE,
    FRAME_WORLD,
    NS_APEX,
    NS_PERCEPTION,
    REL_INSTANCE_MASK,
    REL_LABEL_INFO,
    REL_LATENTS,
    REL_MARKERS,
    TOPIC_APEX_DETECTIONS,
    TOPIC_COLOR_IMAGE,
    TOPIC_DEPTH_IMAGE,
    TOPIC_JOINT_STATES,
    TOPIC_PERCEPTION_OBJECTS,
    TOPIC_RGBD_INFO,
    TOPIC_TF,
    ns_topic,
)
from workcell.errors import BagError, InputError
from workcell.records import RGBDFrame, RobotState
from workcell.ros.joint_states import JointStateHistory

NAMESPACES = {"apex": NS_APEX}  # every other pipeline publishes under /perception


@dataclass
class ReplayConfig:
    """What to replay and through which pipeline."""

    pipeline: str
    """Registered pipeline name (workcell.pipelines.PIPELINES)."""
    output: str
    """Output bag directory (must not exist unless ``overwrite``)."""
    seed: int = 0
    """Seed of numpy, random and torch."""
    pipeline_options: dict[str, Any] = field(default_factory=dict)
    color_topic: str = TOPIC_COLOR_IMAGE
    depth_topic: str = TOPIC_DEPTH_IMAGE
    info_topic: str = TOPIC_RGBD_INFO
    world_frame: str = FRAME_WORLD
    namespace: str = ""
    """Output namespace; default /apex for apex, /perception otherwise."""
    max_stamp_skew_ns: int = 0
    """Colour and depth must carry the same stamp (the contract); raise for other bags."""
    tf_tolerance_ns: int = 100_000_000
    """Nearest /tf transform within this of the frame's stamp."""
    joint_state_topic: str = TOPIC_JOINT_STATES
    joint_state_tolerance_ns: int = 100_000_000
    """Nearest joint state within this of the frame's stamp (the node's ``joint_state_tolerance_s``)."""
    max_frames: int = 0
    """Stop after this many frames (0: all)."""
    overwrite: bool = False
    progress: bool = True


@dataclass
class ReplayReport:
    """What a replay did."""

    frames: int = 0
    skipped: Counter = field(default_factory=Counter)
    """Reason -> frames that could not be processed."""
    notes: Counter = field(default_factory=Counter)
    """Things worth knowing that did not stop a frame."""
    outputs: dict[str, int] = field(default_factory=dict)
    copied: int = 0

    def summary(self) -> str:
        skipped = ", ".join(f"{n} {why}" for why, n in self.skipped.items()) or "none"
        outs = ", ".join(f"{t}: {n}" for t, n in sorted(self.outputs.items()))
        notes = "".join(f"; {n} {why}" for why, n in self.notes.items())
        return (
            f"{self.frames} frames processed (skipped: {skipped}); copied {self.copied} messages; wrote {outs}{notes}"
        )


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2**32))
    if "torch" in sys.modules:
        import torch

        torch.manual_seed(seed)


WITH_ROBOT = "frames with the robot's joint state"
NO_JOINT_STATE = "frames without a usable joint state (no self-filter)"
NO_ROBOT_BASE = f"frames without the robot's base on TF (world <- {FRAME_ROBOT_BASE}; no self-filter)"


class JointStates(JointStateHistory):
    """A bag's joint states by stamp, kept serialised (a long recording stays small); decoded when asked for."""

    def __init__(self, bag: BagReader, topic: str = TOPIC_JOINT_STATES) -> None:
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import JointState

        from workcell.ros.conversions import stamp_to_ns

        super().__init__(decode=lambda data: deserialize_message(data, JointState))
        self.undecodable = 0
        if topic in bag.topics:
            for m in bag.messages([topic]):
                try:
                    self.add(stamp_to_ns(deserialize_message(m.data, JointState).header.stamp), m.data)
                except (ValueError, TypeError, RuntimeError):  # rclpy raises these on bad CDR
                    self.undecodable += 1


def robot_state_of(
    frame: RGBDFrame,
    joints: JointStates,
    tf,
    config: ReplayConfig,
    notes: Counter,  # noqa: ANN001 - TfBuffer
) -> RobotState | None:
    """The robot's state at ``frame``'s stamp from the bag's joint states and TF, or None (counted in ``notes``)."""
    from workcell.ros.tf_buffer import TransformError

    try:
        T_wb = tf.lookup(config.world_frame, FRAME_ROBOT_BASE, frame.stamp_ns, config.tf_tolerance_ns)
    except TransformError:
        notes[NO_ROBOT_BASE] += 1
        return None
    robot = joints.window(frame.stamp_ns, config.joint_state_tolerance_ns).robot_state(T_wb)
    notes[WITH_ROBOT if robot is not None else NO_JOINT_STATE] += 1
    return robot


def output_topics(ns: str, apex: bool) -> dict[str, tuple[str, dict]]:
    """Output topic -> (type, QoS profile dict) for a namespace."""
    det = (
        (TOPIC_APEX_DETECTIONS, "vision_msgs/msg/Detection2DArray")
        if apex
        else (TOPIC_PERCEPTION_OBJECTS, "vision_msgs/msg/Detection3DArray")
    )
    if ns not in (NS_APEX, NS_PERCEPTION):
        det = (ns_topic(ns, "detections" if apex else "objects"), det[1])
    return {
        ns_topic(ns, REL_INSTANCE_MASK): ("sensor_msgs/msg/Image", sensor_qos_dict()),
        det[0]: (det[1], sensor_qos_dict()),
        ns_topic(ns, REL_LATENTS): ("workcell_msgs/msg/ObjectLatents", sensor_qos_dict()),
        ns_topic(ns, REL_MARKERS): ("visualization_msgs/msg/MarkerArray", sensor_qos_dict()),
        ns_topic(ns, REL_LABEL_INFO): ("vision_msgs/msg/LabelInfo", latched_qos_dict()),
        TOPIC_TF: ("tf2_msgs/msg/TFMessage", make_qos("reliable", "volatile", "keep_last", 100)),
    }


def replay(bag_path: str | os.PathLike[str], config: ReplayConfig) -> ReplayReport:
    """Run ``config.pipeline`` over the bag and write ``config.output``. See the module docstring.

    A colour/depth pair waits for the first camera_info (drivers often send it just
    after the images); pairs whose partner never comes are dropped after 2 s of bag time.
    """
    from rclpy.serialization import serialize_message

    from workcell.pipelines import make_pipeline
    from workcell.ros import conversions as conv

    report = ReplayReport()
    apex = config.pipeline == "apex"
    ns = config.namespace or NAMESPACES.get(config.pipeline, NS_PERCEPTION)
    outs = output_topics(ns, apex)
    det_topic = next(t for t, (ty, _) in outs.items() if ty.startswith("vision_msgs/msg/Detection"))

    with BagReader(bag_path) as bag:
        bag.check_topics([config.color_topic, config.depth_topic, config.info_topic])
        seed_everything(config.seed)
        pipeline = make_pipeline(config.pipeline, **config.pipeline_options)
        seed_everything(config.seed)  # again: building the pipeline may have drawn numbers
        pipeline.reset()
        wcfg = BagWriterConfig(overwrite=config.overwrite, chunk_size=4 * 1024 * 1024, flush_interval_s=1e9)
        assembler = FrameAssembler(
            FrameConfig(
                color_topic=config.color_topic,
                depth_topic=config.depth_topic,
                info_topic=config.info_topic,
                world_frame=config.world_frame,
                max_stamp_skew_ns=config.max_stamp_skew_ns,
                tf_tolerance_ns=config.tf_tolerance_ns,
            )
        )
        assembler.preload_static(bag)
        joints = JointStates(bag, config.joint_state_topic)
        if joints.undecodable:
            report.notes[f"undecodable {config.joint_state_topic} messages (those ignored)"] += joints.undecodable
        inputs = set(assembler.topics)
        with BagWriter(config.output, wcfg) as out:
            for t in bag.topics.values():
                if t.name in outs and t.name != TOPIC_TF:
                    continue
                out.add_topic(
                    TopicInfo(
                        t.name,
                        t.type,
                        t.offered_qos_profiles,
                        t.serialization_format,
                        t.type_description_hash,
                        MessageDefinition(t.type, t.schema_encoding, t.schema_text) if t.schema_text else None,
                    )
                )
            for name, (type_name, qos) in outs.items():
                out.add_topic(TopicInfo(name, type_name, [qos]))
            report.outputs = dict.fromkeys(outs, 0)

            canon = CdrCanonicaliser()

            def emit(topic: str, msg: Any, log_ns: int) -> None:
                # zero the CDR padding: rclpy leaves it uninitialised (see canonical.py)
                out.write(topic, canon.canonical(serialize_message(msg), outs[topic][0]), log_ns)
                report.outputs[topic] += 1

            def process(item: AssembledFrame) -> None:
                frame, header, log_ns = item.frame, item.color_header, item.log_time_ns
                stamp = frame.stamp_ns
                if len(joints):
                    robot = robot_state_of(frame, joints, assembler.tf, config, report.notes)
                    frame = replace(frame, robot=robot) if robot is not None else frame
                try:
                    scene = pipeline.process(frame)
                except InputError as exc:
                    report.skipped[f"rejected by the pipeline ({exc})"] += 1
                    return
                parent = config.world_frame if frame.T_world_camera is not None else header.frame_id
                mask = conv.mask_to_image(scene.instance_mask, stamp, header.frame_id)
                mask.header = header
                emit(ns_topic(ns, REL_INSTANCE_MASK), mask, log_ns)
                if apex:
                    emit(det_topic, conv.scene_to_detection2d_array(scene, header.frame_id, stamp), log_ns)
                else:
                    emit(det_topic, conv.scene_to_detection3d_array(scene, parent, stamp), log_ns)
                emit(ns_topic(ns, REL_LATENTS), conv.scene_to_latents(scene, stamp, parent), log_ns)
                emit(ns_topic(ns, REL_MARKERS), conv.scene_to_markers(scene, parent, stamp), log_ns)
                emit(
                    ns_topic(ns, REL_LABEL_INFO),
                    # the names the live nodes publish: object_<id> (dreamup3d), track_<id> (apex)
                    conv.label_info(
                        {o.mask_id: f"{'track' if apex else 'object'}_{o.id}" for o in scene.objects},
                        stamp,
                        header.frame_id,
                    ),
                    log_ns,
                )
                tfm = conv.scene_to_tf(scene, parent, stamp)
                if tfm.transforms:
                    emit(TOPIC_TF, tfm, log_ns)
                report.frames += 1

            iterator = bag.messages()
            if config.progress:
                from tqdm import tqdm

                iterator = tqdm(iterator, total=bag.message_count, unit="msg", desc="replay", disable=None)
            for m in iterator:
                if m.topic in outs and m.topic != TOPIC_TF:
                    continue  # replaced by this replay's outputs
                out.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
                report.copied += 1
                if m.topic not in inputs or (config.max_frames and report.frames >= config.max_frames):
                    continue
                for item in assembler.add(m):
                    process(item)
    report.skipped.update(assembler.skipped)
    report.notes.update(
        {k.replace("(T_world_camera = None)", "(outputs in the camera frame)"): v for k, v in assembler.notes.items()}
    )
    if report.frames == 0:
        why = "; ".join(f"{n} {k}" for k, n in report.skipped.items()) or "no colour/depth pairs"
        shutil.rmtree(config.output, ignore_errors=True)
        raise BagError(f"{bag_path}: no frame could be processed ({why})")
    return report
