"""A publisher of the synthetic RGB-D stream, for the recorder tests and benchmark.

Publishes, per frame, colour (rgb8) + aligned depth (16UC1) + both camera_infos on the
realsense-ros topics, ground-truth detections (Detection3DArray) every ``det_every``
frames, and once, on /tf_static (transient local), world -> camera_link ->
camera_color_optical_frame. Messages of frame ``i`` come from :func:`frame_messages`, so a
test can rebuild exactly what was sent. Each published frame is logged (one line, flushed)
to ``--log`` for comparison with what a recorder wrote.

    python -m workcell.bags.synthetic_publisher --frames 60 --rate 30 --log pub.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np
from geometry_msgs.msg import Vector3
from rclpy.serialization import serialize_message
from tf2_msgs.msg import TFMessage
from vision_msgs.msg import BoundingBox3D, Detection3D, Detection3DArray, ObjectHypothesisWithPose

from workcell.bags.synthetic import SyntheticConfig, T_world_camera, frame, intrinsics, stamp_ns
from workcell.constants import (
    FRAME_CAMERA_LINK,
    FRAME_CAMERA_OPTICAL,
    FRAME_WORLD,
    TOPIC_COLOR_IMAGE,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH_IMAGE,
    TOPIC_DEPTH_INFO,
    TOPIC_GT_OBJECTS,
    TOPIC_TF_STATIC,
)
from workcell.records import CameraModel, Pose
from workcell.ros.conversions import (
    camera_model_to_info,
    make_header,
    matrix_to_transform_stamped,
    numpy_to_image,
    pose_to_msg,
)

CAMERA_TOPICS = (TOPIC_COLOR_IMAGE, TOPIC_DEPTH_IMAGE, TOPIC_COLOR_INFO, TOPIC_DEPTH_INFO)


def static_tf(cfg: SyntheticConfig) -> TFMessage:
    """world -> camera_link (at the camera) -> camera_color_optical_frame (REP 103 rotation)."""
    T_wc = T_world_camera(cfg)
    T_w_link = np.eye(4)
    T_w_link[:3, 3] = T_wc[:3, 3]
    T_w_link[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # x forward = down
    T_link_opt = np.linalg.inv(T_w_link) @ T_wc
    return TFMessage(
        transforms=[
            matrix_to_transform_stamped(T_w_link, FRAME_WORLD, FRAME_CAMERA_LINK, cfg.start_ns),
            matrix_to_transform_stamped(T_link_opt, FRAME_CAMERA_LINK, FRAME_CAMERA_OPTICAL, cfg.start_ns),
        ]
    )


def detections(cfg: SyntheticConfig, i: int) -> Detection3DArray:
    t = stamp_ns(cfg, i)
    header = make_header(FRAME_WORLD, t)
    out = Detection3DArray(header=header)
    for k in range(cfg.n_boxes):
        det = Detection3D(header=header, id=f"box_{k}")
        pose = Pose(np.array([0.01 * i, 0.1 * k, cfg.box_height_m / 2]), np.array([0.0, 0.0, 0.0, 1.0]))
        det.bbox = BoundingBox3D(center=pose_to_msg(pose), size=Vector3(x=0.05, y=0.05, z=cfg.box_height_m))
        hyp = ObjectHypothesisWithPose()
        hyp.hypothesis.class_id = "box"
        hyp.hypothesis.score = 1.0
        det.results = [hyp]
        out.detections.append(det)
    return out


def frame_messages(cfg: SyntheticConfig, i: int, det_every: int = 3) -> dict[str, object]:
    """The messages of frame ``i``, by topic (what the publisher sends)."""
    t = stamp_ns(cfg, i)
    rgb, depth, _ = frame(cfg, i)
    cam = CameraModel(cfg.width, cfg.height_px, intrinsics(cfg), frame_id=FRAME_CAMERA_OPTICAL)
    msgs: dict[str, object] = {
        TOPIC_COLOR_IMAGE: numpy_to_image(rgb, "rgb8", t, FRAME_CAMERA_OPTICAL),
        TOPIC_DEPTH_IMAGE: numpy_to_image(depth, "16UC1", t, FRAME_CAMERA_OPTICAL),
        TOPIC_COLOR_INFO: camera_model_to_info(cam, t),
        TOPIC_DEPTH_INFO: camera_model_to_info(cam, t),
    }
    if det_every > 0 and i % det_every == 0:
        msgs[TOPIC_GT_OBJECTS] = detections(cfg, i)
    return msgs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="synthetic_publisher", description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=30, help="frames to publish (0: until killed)")
    parser.add_argument("--rate", type=float, default=30.0, help="frames per second")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--reliable", action="store_true", help="publish images reliable (default: sensor QoS)")
    parser.add_argument("--det-every", type=int, default=3, help="publish detections every N frames (0: never)")
    parser.add_argument("--noise", action="store_true", help="add deterministic pixel noise")
    parser.add_argument("--wait-subscribers", type=float, default=10.0,
                        help="seconds to wait for a subscriber on every topic before publishing")
    parser.add_argument("--wait-topics", nargs="+", default=[],
                        help="the topics whose subscribers --wait-subscribers waits for (default: all)")
    parser.add_argument("--log", default="", help="append one JSON line per published frame to this file")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)

    from workcell.env import apply_ros_environment

    apply_ros_environment()
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from workcell.ros.qos import latched_qos, reliable_qos, sensor_qos

    cfg = replace(SyntheticConfig(), width=args.width, height_px=args.height, rate_hz=args.rate, noise=args.noise)
    rclpy.init()
    node = rclpy.create_node("synthetic_publisher")
    image_qos = reliable_qos(10) if args.reliable else sensor_qos()
    from sensor_msgs.msg import CameraInfo, Image

    pubs = {
        TOPIC_COLOR_IMAGE: node.create_publisher(Image, TOPIC_COLOR_IMAGE, image_qos),
        TOPIC_DEPTH_IMAGE: node.create_publisher(Image, TOPIC_DEPTH_IMAGE, image_qos),
        TOPIC_COLOR_INFO: node.create_publisher(CameraInfo, TOPIC_COLOR_INFO, image_qos),
        TOPIC_DEPTH_INFO: node.create_publisher(CameraInfo, TOPIC_DEPTH_INFO, image_qos),
        TOPIC_GT_OBJECTS: node.create_publisher(Detection3DArray, TOPIC_GT_OBJECTS, sensor_qos()),
    }
    tf_pub = node.create_publisher(TFMessage, TOPIC_TF_STATIC, latched_qos())
    log = open(args.log, "a", encoding="utf-8") if args.log else None  # noqa: SIM115
    counts = dict.fromkeys([*pubs, TOPIC_TF_STATIC], 0)
    t_first = t_last = None
    code = 0
    try:
        tf_pub.publish(static_tf(cfg))
        counts[TOPIC_TF_STATIC] = 1
        deadline = time.monotonic() + args.wait_subscribers
        waited = [p for t, p in pubs.items() if not args.wait_topics or t in args.wait_topics]
        while time.monotonic() < deadline and any(p.get_subscription_count() == 0 for p in waited):
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(0.3)  # let the last matched subscriptions settle
        if log:
            log.write(json.dumps({"event": "start", "time_ns": time.time_ns()}) + "\n")
            log.flush()
        period = 1.0 / args.rate
        t0 = time.monotonic()
        t_first = t_last = None
        i = 0
        # pre-serialise nothing: messages are built per frame, as a driver would
        while args.frames == 0 or i < args.frames:
            target = t0 + i * period
            now = time.monotonic()
            if target > now:
                time.sleep(target - now)
            msgs = frame_messages(cfg, i, args.det_every)
            for topic, msg in msgs.items():
                pubs[topic].publish(serialize_message(msg))
                counts[topic] += 1
            t_last = time.monotonic()
            t_first = t_first if t_first is not None else t_last
            if log:
                log.write(json.dumps({"frame": i, "stamp_ns": stamp_ns(cfg, i), "topics": sorted(msgs),
                                      "time_ns": time.time_ns()}) + "\n")
                log.flush()
            i += 1
        if args.reliable:
            for p in pubs.values():
                p.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
        time.sleep(0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if log:
            log.write(json.dumps({"event": "end", "counts": counts}) + "\n")
            log.close()
        frames = counts[TOPIC_COLOR_IMAGE]
        rate = (frames - 1) / (t_last - t_first) if frames > 1 and t_last and t_last > t_first else 0.0
        print(json.dumps({"published": counts, "rate_hz": rate}), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
