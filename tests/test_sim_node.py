"""The sim_bridge node in its own process (through `workcell launch` and
ros_ws/launch/sim.launch.yaml), driven from this process over real DDS: reset a scene,
receive synchronised colour/depth/camera_info, check the depth against ground truth
through the published TF, run one pick-and-place through the action and check that the
object moved to the target."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SIM_LAUNCH = REPO / "ros_ws" / "launch" / "sim.launch.yaml"


def test_bridge_config_validates_parameters() -> None:
    from sim_bridge.runner import PARAMETER_HELP, BridgeConfig
    from workcell.errors import ConfigError

    BridgeConfig().validate()
    # the node draws the decimated Panda; the core library keeps the datasets' detailed meshes
    assert BridgeConfig().robot_meshes == BridgeConfig().sim_config().robot_meshes == "decimated"
    from sim_bridge.core import SimConfig

    assert SimConfig().robot_meshes == "visual"
    assert set(PARAMETER_HELP) == set(BridgeConfig.__dataclass_fields__)
    for bad in ({"rate_hz": 0.0}, {"resolution": "huge"}, {"camera_mount": "ceiling"}, {"object_count": 9},
                {"camera_eye": [0.0, 0.0]}, {"object_names": ["unicorn"]}, {"real_time_factor": -1.0},
                {"renderer": "vulkan"}, {"object_set": "test"}, {"render_threads": -2}, {"robot_meshes": "coarse"}):
        with pytest.raises(ConfigError):
            BridgeConfig(**bad).validate()


def test_runner_renders_ground_truth_only_on_demand() -> None:
    """ground_truth_on_demand: the mask pass runs only while want_ground_truth() says so
    (the node asks whether /sim/ground_truth/* has a subscriber); frames keep coming."""
    import threading

    from sim_bridge.runner import BridgeConfig, SimRunner

    wanted = threading.Event()
    shots = []
    cfg = BridgeConfig(resolution="64x48", renderer="tiny", real_time_factor=0.0, object_count=1, noise=False)
    r = SimRunner(cfg, on_frame=lambda shot, stamp: shots.append((wanted.is_set(), shot.has_masks)),
                  want_ground_truth=wanted.is_set)
    r.start()
    try:
        deadline = time.monotonic() + 30
        while len(shots) < 5 and time.monotonic() < deadline:
            time.sleep(0.02)
        wanted.set()
        n = len(shots)
        while len(shots) < n + 8 and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        r.stop()
    assert len(shots) >= n + 8
    assert not any(masks for _, masks in shots[:n - 1])  # nobody wanted it: no mask pass
    # at the switch up to three frames rendered without masks may still be in flight: one in the
    # finisher thread, one in its queue (size 1), one captured and waiting for the queue
    assert all(masks for _, masks in shots[n + 3:])


@pytest.mark.ros
def test_node_reset_frames_and_pick_place_over_ros() -> None:
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo, Image
    from tf2_msgs.msg import TFMessage
    from vision_msgs.msg import Detection3DArray
    from workcell_msgs.action import PickPlace
    from workcell_msgs.srv import ResetScene

    from workcell import constants as C
    from workcell.env import apply_ros_environment
    from workcell.geometry import deproject_depth, quaternion_from_yaw, transform_points, yaw_of_quaternion
    from workcell.launch.session import LaunchSession
    from workcell.records import Pose
    from workcell.ros.conversions import (
        camera_info_to_model,
        depth_image_to_meters,
        image_to_mask,
        image_to_numpy,
        msg_to_pose,
        pose_to_msg,
        stamp_to_ns,
        transform_stamped_to_matrix,
    )
    from workcell.ros.qos import latched_qos, sensor_qos

    apply_ros_environment()
    args = {"resolution": "320x240", "rate_hz": "10.0", "scene_seed": "1", "object_count": "2", "noise": "false"}
    with LaunchSession(SIM_LAUNCH, args) as s:
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = rclpy.create_node("sim_node_test", context=context)
            ex = SingleThreadedExecutor(context=context)
            ex.add_node(node)
            msgs: dict[str, dict[int, object]] = {k: {} for k in ("color", "depth", "cinfo", "dinfo", "mask")}
            latest: dict[str, object] = {}

            def keep(kind):
                def cb(m):
                    msgs[kind][stamp_to_ns(m.header.stamp)] = m
                    if len(msgs[kind]) > 40:
                        msgs[kind].pop(min(msgs[kind]))
                return cb

            for kind, typ, topic in (("color", Image, C.TOPIC_COLOR_IMAGE), ("depth", Image, C.TOPIC_DEPTH_IMAGE),
                                     ("cinfo", CameraInfo, C.TOPIC_COLOR_INFO), ("dinfo", CameraInfo, C.TOPIC_DEPTH_INFO),
                                     ("mask", Image, C.TOPIC_GT_INSTANCE_MASK)):
                node.create_subscription(typ, topic, keep(kind), sensor_qos())
            node.create_subscription(Detection3DArray, C.TOPIC_GT_OBJECTS, lambda m: latest.__setitem__("objects", m),
                                     sensor_qos())
            tf_static: dict[tuple[str, str], np.ndarray] = {}

            def on_tf(m):
                for t in m.transforms:
                    tf_static[(t.header.frame_id, t.child_frame_id)] = transform_stamped_to_matrix(t)

            node.create_subscription(TFMessage, C.TOPIC_TF_STATIC, on_tf, latched_qos())

            def spin_until(pred, timeout):
                deadline = time.monotonic() + timeout
                while not pred() and time.monotonic() < deadline:
                    assert s.proc.poll() is None, s.tail()  # the launch (and the node) must stay up
                    ex.spin_once(timeout_sec=0.05)
                return pred()

            # --- reset a scene through the service ----------------------------------------
            cli = node.create_client(ResetScene, C.SERVICE_RESET_SCENE)
            assert spin_until(cli.service_is_ready, 90), s.tail()
            bad = cli.call_async(ResetScene.Request(seed=5, object_names=["unicorn"]))
            assert spin_until(bad.done, 30)
            assert not bad.result().success and "unicorn" in bad.result().message  # refused, node keeps running
            fut = cli.call_async(ResetScene.Request(seed=7, object_names=["sugar_box", "tomato_soup_can"]))
            assert spin_until(fut.done, 60), s.tail()
            res = fut.result()
            assert res.success, res.message
            assert list(res.object_ids) == ["sugar_box", "tomato_soup_can"]
            t_reset = time.time_ns()

            # --- synchronised colour / depth / camera_info of the new scene ------------------
            def synced():
                common = set(msgs["color"]) & set(msgs["depth"]) & set(msgs["cinfo"]) & set(msgs["dinfo"]) & set(msgs["mask"])
                return sorted(t for t in common if t > t_reset)

            assert spin_until(lambda: len(synced()) >= 2, 60), {k: len(v) for k, v in msgs.items()}
            assert spin_until(lambda: len(tf_static) >= 3, 20), tf_static.keys()
            stamp = synced()[-1]
            color, depth, cinfo = msgs["color"][stamp], msgs["depth"][stamp], msgs["cinfo"][stamp]
            assert (color.encoding, depth.encoding, color.width, color.height) == ("rgb8", "16UC1", 320, 240)
            assert color.header.frame_id == depth.header.frame_id == cinfo.header.frame_id == C.FRAME_CAMERA_OPTICAL
            assert image_to_numpy(color).shape == (240, 320, 3)
            cam = camera_info_to_model(cinfo)
            assert cinfo.distortion_model == "plumb_bob" and abs(cam.fx - 307.5) < 1e-6
            # depth + camera_info + TF land on the ground-truth objects
            T = (tf_static[(C.FRAME_WORLD, C.FRAME_CAMERA_LINK)]
                 @ tf_static[(C.FRAME_CAMERA_LINK, C.FRAME_CAMERA_OPTICAL)])
            pts, idx = deproject_depth(depth_image_to_meters(depth), cam)
            world = transform_points(T, pts)
            mask = image_to_mask(msgs["mask"][stamp]).reshape(-1)[idx]
            assert spin_until(lambda: "objects" in latest, 10)
            gt = {d.id: d for d in latest["objects"].detections}
            for k, name in enumerate(res.object_ids, start=1):
                sel = world[mask == k]
                assert len(sel) > 30, name
                centre = np.array([gt[name].bbox.center.position.x, gt[name].bbox.center.position.y,
                                   gt[name].bbox.center.position.z])
                size = np.array([gt[name].bbox.size.x, gt[name].bbox.size.y, gt[name].bbox.size.z])
                assert np.median(np.linalg.norm(sel - centre, axis=1)) < np.linalg.norm(size) / 2 + 0.01, name
            assert T.shape == (4, 4) and abs(tf_static[(C.FRAME_WORLD, C.FRAME_ROBOT_BASE)][0, 3] + 0.55) < 1e-9

            # --- one pick-and-place through the action --------------------------------------
            start = msg_to_pose(res.poses[0])
            other = msg_to_pose(res.poses[1]).position[:2]
            target = None
            for x in np.linspace(-0.15, 0.12, 7):
                for y in np.linspace(-0.22, 0.22, 9):
                    xy = np.array([x, y])
                    if np.linalg.norm(xy - other) > 0.22 and np.linalg.norm(xy - start.position[:2]) > 0.1:
                        target = xy
                        break
                if target is not None:
                    break
            assert target is not None
            yaw = 0.6
            ac = ActionClient(node, PickPlace, C.ACTION_PICK_PLACE)
            assert spin_until(lambda: ac.server_is_ready(), 30)
            feedback: list[str] = []
            goal = PickPlace.Goal(object_id="sugar_box", pick_pose=res.poses[0], object_size=res.sizes[0],
                                  place_pose=pose_to_msg(Pose(np.array([target[0], target[1], 0.0]), quaternion_from_yaw(yaw))))
            n_frames_before = len(msgs["color"])
            t_goal = time.time_ns()
            send = ac.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback.phase))
            assert spin_until(send.done, 30)
            handle = send.result()
            assert handle.accepted
            rfut = handle.get_result_async()
            assert spin_until(rfut.done, 240), s.tail()
            result = rfut.result().result
            assert result.success, result.message
            assert {"approach", "grasp", "lift", "move", "place", "release"} <= set(feedback), feedback
            assert result.position_error < 0.02 and result.yaw_error < np.deg2rad(10)
            # frames kept coming while the arm moved
            during = [t for t in msgs["color"] if t > t_goal]
            assert len(during) >= 5, (n_frames_before, len(during))
            # the ground truth topic shows the object at the target
            latest.pop("objects", None)
            assert spin_until(lambda: "objects" in latest and stamp_to_ns(latest["objects"].header.stamp) > t_goal, 10)
            d = {x.id: x for x in latest["objects"].detections}["sugar_box"]
            p = d.bbox.center.position
            assert np.hypot(p.x - target[0], p.y - target[1]) < 0.02
            q = d.bbox.center.orientation
            assert abs(np.angle(np.exp(1j * (yaw_of_quaternion(np.array([q.x, q.y, q.z, q.w])) - yaw)))) < np.deg2rad(10)
            ex.shutdown()
            node.destroy_node()
        finally:
            rclpy.shutdown(context=context)
        rc = s.stop()
        out = s.output
    assert rc == 0, out
    assert "Traceback" not in out, out
