"""The dreamup3d_perception node in its own process (through `workcell launch` and
ros_ws/launch/perception.launch.yaml), fed over real DDS with 640x480 RGB-D frames rendered here by
sim_bridge.core plus the world <- camera transform on /tf_static: it must publish the instance mask,
boxes in `world`, latents and markers with the input stamp, keep ids over frames of a static scene,
and keep running after bad input (reported on /diagnostics). With a clutter-preset checkpoint (a self-filter
margin) it takes each frame's robot state from /joint_states and world <- panda_link0 on /tf_static."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / "ros_ws" / "launch" / "perception.launch.yaml"
CHECKPOINT = Path(os.environ.get("DREAMUP3D_TEST_CHECKPOINT", REPO / "models" / "dreamup3d_cpu" / "model.pt"))


def render_scene(n: int = 3, seed: int = 2_000_321):
    """n noisy 640x480 renders of one static test-range scene from the dataset's front view, with the robot's
    joint names and positions as sim_bridge publishes them on /joint_states, and its base (world <- panda_link0)."""
    from sim_bridge.core import CameraConfig, SimConfig, Workcell

    cam = CameraConfig.d435(640, 480).look_at((0.62, 0.0, 0.50), (0.0, 0.0, 0.03))
    with Workcell(SimConfig(seed=0)) as wc:
        wc.reset(seed=seed, n_objects=3, object_set="train")
        shots = [wc.render(camera=cam, noise=True) for _ in range(n)]
        names, q, _, _ = wc.joint_state()
        T_world_base = np.eye(4)
        T_world_base[:3, 3] = wc.cfg.robot_base
    return shots, names, q, T_world_base


def render_frames(n: int = 3, seed: int = 2_000_321):
    """n noisy 640x480 renders of one static test-range scene from the dataset's front view."""
    return render_scene(n, seed)[0]


@pytest.mark.ros
def test_node_turns_sim_frames_into_detections_over_dds() -> None:
    if not CHECKPOINT.exists():
        pytest.skip(f"{CHECKPOINT} is not shipped")
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image
    from tf2_msgs.msg import TFMessage
    from vision_msgs.msg import Detection3DArray
    from visualization_msgs.msg import MarkerArray
    from workcell_msgs.msg import ObjectLatents

    from workcell import constants as C
    from workcell.env import apply_ros_environment
    from workcell.launch.session import LaunchSession
    from workcell.ros.conversions import (
        camera_model_to_info,
        image_to_mask,
        latents_to_dict,
        matrix_to_transform_stamped,
        meters_to_depth_image,
        numpy_to_image,
        stamp_to_ns,
    )
    from workcell.ros.diagnostics import status_values
    from workcell.ros.qos import latched_qos, reliable_qos, sensor_qos

    shots = render_frames()
    apply_ros_environment()
    with LaunchSession(LAUNCH, {"checkpoint": str(CHECKPOINT)}) as session:
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = rclpy.create_node("dreamup3d_test", context=context)
            ex = SingleThreadedExecutor(context=context)
            ex.add_node(node)
            got: dict[str, dict[int, object]] = {"mask": {}, "obj": {}, "lat": {}, "mk": {}}
            diags: list[dict[str, str]] = []

            def keep(kind):
                return lambda m: got[kind].__setitem__(stamp_to_ns(m.header.stamp), m)

            node.create_subscription(Image, "/perception/instance_mask", keep("mask"), sensor_qos())
            node.create_subscription(Detection3DArray, C.TOPIC_PERCEPTION_OBJECTS, keep("obj"), sensor_qos())
            node.create_subscription(ObjectLatents, "/perception/latents", keep("lat"), sensor_qos())
            node.create_subscription(MarkerArray, "/perception/markers",
                                     lambda m: got["mk"].__setitem__(len(got["mk"]), m), sensor_qos())

            def on_diag(m):
                for s in m.status:
                    if "dreamup3d" in s.name:
                        diags.append(status_values(s))

            node.create_subscription(DiagnosticArray, C.TOPIC_DIAGNOSTICS, on_diag, reliable_qos(10))
            pub_c = node.create_publisher(Image, C.TOPIC_COLOR_IMAGE, sensor_qos())
            pub_d = node.create_publisher(Image, C.TOPIC_DEPTH_IMAGE, sensor_qos())
            pub_i = node.create_publisher(type(camera_model_to_info(shots[0].frame.camera, 0)), C.TOPIC_DEPTH_INFO, sensor_qos())
            pub_tf = node.create_publisher(TFMessage, C.TOPIC_TF_STATIC, latched_qos(1))
            T = shots[0].frame.T_world_camera
            pub_tf.publish(TFMessage(transforms=[matrix_to_transform_stamped(T, C.FRAME_WORLD, C.FRAME_CAMERA_OPTICAL, 0)]))

            def spin_until(pred, timeout):
                deadline = time.monotonic() + timeout
                while not pred() and time.monotonic() < deadline:
                    ex.spin_once(timeout_sec=0.05)
                return pred()

            assert spin_until(lambda: pub_c.get_subscription_count() > 0 and pub_d.get_subscription_count() > 0 and diags,
                              120), session.tail()

            def send(shot, stamp, color=None):
                fr = shot.frame
                pub_i.publish(camera_model_to_info(fr.camera, stamp))
                pub_d.publish(meters_to_depth_image(fr.depth, stamp, C.FRAME_CAMERA_OPTICAL))
                pub_c.publish(color if color is not None else numpy_to_image(fr.rgb, "rgb8", stamp, C.FRAME_CAMERA_OPTICAL))

            t0 = 2_000_000_000_000
            stamps = [t0 + i * 200_000_000 for i in range(len(shots))]
            for shot, st in zip(shots, stamps):
                for _ in range(3):  # best effort: resend the same stamped frame if nothing came back
                    send(shot, st)
                    if spin_until(lambda st=st: all(st in got[k] for k in ("mask", "obj", "lat")), 20):
                        break
            done = [st for st in stamps if all(st in got[k] for k in ("mask", "obj", "lat"))]
            assert len(done) == len(stamps), (len(done), session.tail())

            id_sets = []
            for shot, st in zip(shots, stamps):
                mask = image_to_mask(got["mask"][st])
                det, lat = got["obj"][st], latents_to_dict(got["lat"][st])
                assert mask.shape == (480, 640) and got["mask"][st].header.frame_id == C.FRAME_CAMERA_OPTICAL
                assert det.header.frame_id == C.FRAME_WORLD
                ids = {d.id for d in det.detections}
                assert ids == set(lat) and len(ids) == len(set(np.unique(mask).tolist()) - {0}) >= 1
                gt = shot.instance_mask
                assert ((mask > 0) & (gt > 0)).sum() > 0.5 * (mask > 0).sum()  # masks lie on the objects
                for d in det.detections:  # boxes in world: near the table, sensible size
                    c, s = d.bbox.center.position, d.bbox.size
                    assert abs(c.x) < 0.5 and abs(c.y) < 0.5 and -0.02 < c.z < 0.4
                    assert 0.005 < max(s.x, s.y, s.z) < 0.5
                assert all(v.ndim == 1 and v.size > 0 and np.isfinite(v).all() for v in lat.values())
                id_sets.append(ids)
            assert id_sets[0] == id_sets[-1], id_sets  # static scene: the same ids in every frame
            assert got["mk"], "no markers"

            # bad input: wrong encoding, zero depth -> rejected, counted; the node keeps running
            bad = t0 + 10**10
            send(shots[0], bad, color=numpy_to_image(np.zeros((480, 640), np.uint8), "mono8", bad, C.FRAME_CAMERA_OPTICAL))
            # one bad frame at a time: the node keeps only the latest pending frame (a newer one replaces it)
            assert spin_until(lambda: diags and int(diags[-1].get("rejected", 0)) >= 1, 20), diags[-1:]
            pub_d.publish(meters_to_depth_image(np.zeros((480, 640), np.float32), bad + 1, C.FRAME_CAMERA_OPTICAL))
            pub_c.publish(numpy_to_image(shots[0].frame.rgb, "rgb8", bad + 1, C.FRAME_CAMERA_OPTICAL))

            def reported():
                return diags and int(diags[-1].get("rejected", 0)) >= 2

            assert spin_until(reported, 20), diags[-1:]
            after = t0 + 2 * 10**10
            for _ in range(3):
                send(shots[1], after)
                if spin_until(lambda: after in got["obj"], 20):
                    break
            assert after in got["obj"], session.tail()
            # the reset service forgets ids; start-only parameters are refused, not silently ignored
            from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
            from rcl_interfaces.srv import SetParameters
            from std_srvs.srv import Trigger

            def call(cli, req):
                assert cli.wait_for_service(timeout_sec=20), cli.srv_name
                fut = cli.call_async(req)
                assert spin_until(fut.done, 20), cli.srv_name
                return fut.result()

            assert call(node.create_client(Trigger, "/perception/reset"), Trigger.Request()).success
            req = SetParameters.Request(parameters=[Parameter(name="world_frame", value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value="elsewhere"))])
            res = call(node.create_client(SetParameters, "/dreamup3d_perception/set_parameters"), req).results[0]
            assert not res.successful and "read-only" in res.reason, res
            assert session.proc.poll() is None
        finally:
            # destroy the node before the context: a live participant would keep its publishers on
            # this test run's ROS domain and disturb the later tests (seen: recorded QoS, frames)
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=context)


@pytest.mark.ros
def test_clutter_model_takes_the_robot_state_from_joint_states_and_tf_static(tmp_path: Path) -> None:
    """A clutter-preset checkpoint (the shrunk clutter_test, 2 cm self-filter margin) in its own process: the node
    subscribes /joint_states, and every frame published with sim_bridge's joint state beside it (and world <-
    panda_link0 on /tf_static) is processed with it ("frames without joint state" stays 0 on /diagnostics); a
    frame with no joint state near its stamp, and one whose joint state lacks a finger joint, are processed
    without it, counted, and the reason shown; the arm's and the gripper's joints in two messages are merged."""
    import rclpy
    import torch
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo, Image, JointState
    from tf2_msgs.msg import TFMessage
    from vision_msgs.msg import Detection3DArray

    from dreamup3d_perception.checkpoint import save_checkpoint
    from dreamup3d_perception.config import get_preset
    from dreamup3d_perception.model import DreamUp3D
    from workcell import constants as C
    from workcell.env import apply_ros_environment
    from workcell.launch.session import LaunchSession
    from workcell.ros.conversions import (
        camera_model_to_info,
        make_header,
        matrix_to_transform_stamped,
        meters_to_depth_image,
        numpy_to_image,
        stamp_to_ns,
    )
    from workcell.ros.diagnostics import status_values
    from workcell.ros.qos import latched_qos, reliable_qos, sensor_qos

    torch.manual_seed(0)
    checkpoint = tmp_path / "clutter_test" / "model.pt"
    save_checkpoint(checkpoint, DreamUp3D(get_preset("clutter_test")))
    shots, names, q, T_world_base = render_scene(n=2)
    apply_ros_environment()
    with LaunchSession(LAUNCH, {"checkpoint": str(checkpoint)}) as session:
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = rclpy.create_node("dreamup3d_robot_test", context=context)
            ex = SingleThreadedExecutor(context=context)
            ex.add_node(node)
            got: dict[int, Detection3DArray] = {}
            diags: list[dict[str, str]] = []
            node.create_subscription(
                Detection3DArray, C.TOPIC_PERCEPTION_OBJECTS, lambda m: got.__setitem__(stamp_to_ns(m.header.stamp), m),
                sensor_qos(),
            )

            def on_diag(m):
                diags.extend(status_values(s) for s in m.status if "dreamup3d" in s.name)

            node.create_subscription(DiagnosticArray, C.TOPIC_DIAGNOSTICS, on_diag, reliable_qos(10))
            pub_c = node.create_publisher(Image, C.TOPIC_COLOR_IMAGE, sensor_qos())
            pub_d = node.create_publisher(Image, C.TOPIC_DEPTH_IMAGE, sensor_qos())
            pub_i = node.create_publisher(CameraInfo, C.TOPIC_DEPTH_INFO, sensor_qos())
            pub_j = node.create_publisher(JointState, C.TOPIC_JOINT_STATES, reliable_qos(10))
            pub_tf = node.create_publisher(TFMessage, C.TOPIC_TF_STATIC, latched_qos(1))
            T = shots[0].frame.T_world_camera
            pub_tf.publish(TFMessage(transforms=[
                matrix_to_transform_stamped(T, C.FRAME_WORLD, C.FRAME_CAMERA_OPTICAL, 0),
                matrix_to_transform_stamped(T_world_base, C.FRAME_WORLD, C.FRAME_ROBOT_BASE, 0),
            ]))

            def spin_until(pred, timeout):
                deadline = time.monotonic() + timeout
                while not pred() and time.monotonic() < deadline:
                    ex.spin_once(timeout_sec=0.05)
                return pred()

            # the node subscribes /joint_states only for a model with a self-filter margin
            ready = (pub_c, pub_d, pub_j)
            assert spin_until(lambda: all(p.get_subscription_count() > 0 for p in ready) and diags, 120), session.tail()

            def joints(stamp, skip=()):
                keep = [k for k, n in enumerate(names) if n not in skip]
                pub_j.publish(JointState(header=make_header("", stamp), name=[names[k] for k in keep],
                                         position=[float(q[k]) for k in keep]))
                spin_until(lambda: False, 0.3)  # the joint state (reliable) is in before the frame

            def frame_out(shot, stamp):
                fr = shot.frame
                for _ in range(3):  # best effort: resend the same stamped frame if nothing came back
                    pub_i.publish(camera_model_to_info(fr.camera, stamp))
                    pub_d.publish(meters_to_depth_image(fr.depth, stamp, C.FRAME_CAMERA_OPTICAL))
                    pub_c.publish(numpy_to_image(fr.rgb, "rgb8", stamp, C.FRAME_CAMERA_OPTICAL))
                    if spin_until(lambda: stamp in got, 30):
                        return True
                return False

            def diag_shows(pred):
                return spin_until(lambda: bool(diags) and pred(diags[-1]), 20)

            t0 = 2_000_000_000_000
            stamps = [t0 + i * 200_000_000 for i in range(len(shots))]
            for shot, st in zip(shots, stamps):
                joints(st - 10_000_000)  # 10 ms before the frame, as a 30 Hz publisher has one
                assert frame_out(shot, st), session.tail()
            # the /diagnostics snapshot after both frames went out (a status may be published between the count
            # of a frame's joint state and the count of its output)
            assert diag_shows(
                lambda d: int(d.get("frames with joint state", 0)) >= len(stamps)
                and int(d.get("frames out", 0)) >= len(stamps)
            ), diags[-1:]
            last = diags[-1]
            assert last["self filter"].startswith("on") and last["frames without joint state"] == "0", last
            assert int(last["frames out"]) >= len(stamps) and "last joint state problem" not in last, last

            # no joint state within joint_state_tolerance_s (0.1 s) of the frame: processed without it, counted
            far = t0 + 10**10
            assert frame_out(shots[0], far), session.tail()
            assert diag_shows(lambda d: d.get("frames without joint state") == "1"), diags[-1:]
            assert "ms from the frame" in diags[-1]["last joint state problem"], diags[-1]
            # a joint state without the second finger joint: processed without it, counted, the joint named
            lacking = t0 + 2 * 10**10
            joints(lacking, skip=("panda_finger_joint2",))
            assert frame_out(shots[1], lacking), session.tail()
            assert diag_shows(lambda d: d.get("frames without joint state") == "2"), diags[-1:]
            assert "lack panda_finger_joint2" in diags[-1]["last joint state problem"], diags[-1]
            # the arm's joints and the gripper's in two messages (a driver that publishes them apart): merged
            split = t0 + 3 * 10**10
            joints(split - 5_000_000, skip=("panda_finger_joint1", "panda_finger_joint2"))
            joints(split + 3_000_000, skip=tuple(n for n in names if "finger" not in n))
            assert frame_out(shots[0], split), session.tail()
            assert diag_shows(lambda d: int(d.get("frames with joint state", 0)) == len(stamps) + 1), diags[-1:]
            assert diags[-1].get("frames without joint state") == "2", diags[-1]
            assert session.proc.poll() is None
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=context)
