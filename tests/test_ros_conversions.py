"""workcell.ros: message <-> record conversions, QoS profiles and the diagnostics counters."""

from __future__ import annotations

import array

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, Image

from workcell.errors import CameraInfoError, InputError
from workcell.records import CameraModel, ObjectEstimate, Pose, SceneEstimate
from workcell.ros import conversions as cv
from workcell.ros import diagnostics as dg
from workcell.ros import qos

RNG = np.random.default_rng(0)


def _cam(w: int = 64, h: int = 48) -> CameraModel:
    K = np.array([[50.0, 0, w / 2], [0, 52.0, h / 2], [0, 0, 1]])
    return CameraModel(width=w, height=h, K=K)


def _scene() -> SceneEstimate:
    mask = np.zeros((48, 64), np.uint16)
    mask[5:15, 10:30] = 1
    mask[20:40, 40:50] = 2
    q = np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)])
    objs = [
        ObjectEstimate(id="1", mask_id=1, score=0.9, pose=Pose(np.array([0.1, 0.2, 0.05]), q), size=np.array([0.05, 0.06, 0.1]),
                       latent=np.arange(8, dtype=np.float32), class_id="mug"),
        ObjectEstimate(id="2", mask_id=2, score=0.5, pose=Pose(np.array([-0.1, 0.0, 0.02]), np.array([0, 0, 0, 1.0])),
                       size=np.array([0.1, 0.1, 0.04]), latent=-np.arange(8, dtype=np.float32), bbox2d=(45.0, 30.0, 10.0, 20.0)),
    ]
    return SceneEstimate(stamp_ns=1_700_000_000_123_456_789, instance_mask=mask, objects=objs)


def test_stamp_round_trip() -> None:
    for ns in (0, 1, 999_999_999, 1_000_000_000, 1_700_000_000_123_456_789):
        assert cv.stamp_to_ns(cv.ns_to_stamp(ns)) == ns
    with pytest.raises(InputError):
        cv.ns_to_stamp(-1)


@pytest.mark.parametrize(
    "encoding,shape,dtype",
    [("rgb8", (48, 64, 3), np.uint8), ("mono8", (48, 64), np.uint8), ("16UC1", (48, 64), np.uint16),
     ("32FC1", (48, 64), np.float32), ("bgra8", (3, 5, 4), np.uint8)],
)
def test_image_round_trip_survives_serialisation(encoding: str, shape: tuple, dtype: type) -> None:
    arr = (RNG.random(shape) * 200).astype(dtype)
    msg = cv.numpy_to_image(arr, encoding, 42, "cam")
    back = deserialize_message(serialize_message(msg), Image)
    out = cv.image_to_numpy(back)
    assert out.dtype == dtype and out.shape == shape
    np.testing.assert_array_equal(out, arr)
    assert back.header.frame_id == "cam" and cv.stamp_to_ns(back.header.stamp) == 42


def test_image_with_row_padding_and_big_endian() -> None:
    arr = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    padded = np.zeros((3, 6), dtype=">u2")
    padded[:, :4] = arr
    msg = Image(height=3, width=4, encoding="16UC1", is_bigendian=1, step=12, data=array.array("B", padded.tobytes()))
    np.testing.assert_array_equal(cv.image_to_numpy(msg), arr)


def test_bad_images_are_rejected_with_the_cause() -> None:
    good = cv.numpy_to_image(np.zeros((4, 5, 3), np.uint8), "rgb8", 0, "f")
    with pytest.raises(InputError, match="not accepted"):
        cv.image_to_numpy(good, expected_encodings=["16UC1"])
    bad = cv.numpy_to_image(np.zeros((4, 5, 3), np.uint8), "rgb8", 0, "f")
    bad.encoding = "yuv422_weird"
    with pytest.raises(InputError, match="unsupported"):
        cv.image_to_numpy(bad)
    short = cv.numpy_to_image(np.zeros((4, 5, 3), np.uint8), "rgb8", 0, "f")
    short.data = array.array("B", bytes(10))
    with pytest.raises(InputError, match="bytes"):
        cv.image_to_numpy(short)
    step = cv.numpy_to_image(np.zeros((4, 5, 3), np.uint8), "rgb8", 0, "f")
    step.step = 7
    with pytest.raises(InputError, match="step"):
        cv.image_to_numpy(step)
    empty = Image(encoding="rgb8")
    with pytest.raises(InputError, match="empty"):
        cv.image_to_numpy(empty)
    with pytest.raises(InputError, match="dtype"):
        cv.numpy_to_image(np.zeros((4, 5, 3), np.float32), "rgb8", 0, "f")
    with pytest.raises(InputError, match="shape"):
        cv.numpy_to_image(np.zeros((4, 5), np.uint8), "rgb8", 0, "f")


def test_depth_to_meters_mm_and_float_with_nan() -> None:
    mm = np.array([[0, 1000], [1234, 65535]], np.uint16)
    d = cv.depth_image_to_meters(cv.numpy_to_image(mm, "16UC1", 0, "f"))
    assert d.dtype == np.float32
    np.testing.assert_allclose(d, mm * 0.001, rtol=1e-6)
    f = np.array([[np.nan, 1.5], [np.inf, -2.0]], np.float32)
    d = cv.depth_image_to_meters(cv.numpy_to_image(f, "32FC1", 0, "f"))
    np.testing.assert_array_equal(d, [[0, 1.5], [0, 0]])
    assert np.isfinite(d).all()
    with pytest.raises(InputError):
        cv.depth_image_to_meters(cv.numpy_to_image(np.zeros((2, 2, 3), np.uint8), "rgb8", 0, "f"))
    back = cv.depth_image_to_meters(cv.meters_to_depth_image(np.array([[0.5, np.nan], [70.0, 1.2345]]), 0, "f"))
    np.testing.assert_allclose(back, [[0.5, 0], [0, 1.234]], atol=1e-6)


def test_camera_info_round_trip_and_errors() -> None:
    cam = _cam()
    info = deserialize_message(serialize_message(cv.camera_model_to_info(cam, 7)), CameraInfo)
    assert info.distortion_model == "plumb_bob" and len(info.d) == 5
    np.testing.assert_allclose(np.asarray(info.p).reshape(3, 4)[:, :3], cam.K)
    back = cv.camera_info_to_model(info)
    np.testing.assert_allclose(back.K, cam.K)
    assert (back.width, back.height, back.frame_id) == (cam.width, cam.height, cam.frame_id)
    with pytest.raises(CameraInfoError, match="missing or zero"):
        cv.camera_info_to_model(CameraInfo(width=64, height=48))
    nan = cv.camera_model_to_info(cam, 0)
    nan.k = np.full(9, np.nan)
    with pytest.raises(CameraInfoError, match="non-finite"):
        cv.camera_info_to_model(nan)


def test_rgbd_from_msgs_checks_sizes_and_stamps() -> None:
    cam = _cam()
    rgb = (RNG.random((48, 64, 3)) * 255).astype(np.uint8)
    depth = (RNG.random((48, 64)) * 2000).astype(np.uint16)
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.3]
    c = cv.numpy_to_image(rgb, "rgb8", 5, cam.frame_id)
    d = cv.numpy_to_image(depth, "16UC1", 5, cam.frame_id)
    frame = cv.rgbd_from_msgs(c, d, cv.camera_model_to_info(cam, 5), T)
    np.testing.assert_array_equal(frame.rgb, rgb)
    np.testing.assert_allclose(frame.depth, depth * 0.001, rtol=1e-6)
    assert frame.stamp_ns == 5 and frame.T_world_camera is not None
    bgr = cv.numpy_to_image(np.ascontiguousarray(rgb[..., ::-1]), "bgr8", 5, cam.frame_id)
    np.testing.assert_array_equal(cv.rgbd_from_msgs(bgr, d, cv.camera_model_to_info(cam, 5)).rgb, rgb)
    with pytest.raises(InputError, match="differ"):
        cv.rgbd_from_msgs(c, cv.numpy_to_image(depth, "16UC1", 6, "f"), cv.camera_model_to_info(cam, 5))
    with pytest.raises(InputError, match="depth is"):
        cv.rgbd_from_msgs(c, cv.numpy_to_image(depth[:40], "16UC1", 5, "f"), cv.camera_model_to_info(cam, 5))
    with pytest.raises(InputError, match="camera_info is"):
        cv.rgbd_from_msgs(c, d, cv.camera_model_to_info(_cam(32, 24), 5))
    with pytest.raises(InputError, match="T_world_camera"):
        cv.rgbd_from_msgs(c, d, cv.camera_model_to_info(cam, 5), np.eye(3))


def test_pose_and_transform_round_trip() -> None:
    q = RNG.normal(size=4)
    q /= np.linalg.norm(q)
    pose = Pose(np.array([1.0, -2.0, 3.0]), q)
    back = cv.msg_to_pose(cv.pose_to_msg(pose))
    np.testing.assert_allclose(back.matrix(), pose.matrix(), atol=1e-12)
    ts = cv.matrix_to_transform_stamped(pose.matrix(), "world", "thing", 11)
    assert ts.header.frame_id == "world" and ts.child_frame_id == "thing"
    np.testing.assert_allclose(cv.transform_stamped_to_matrix(ts), pose.matrix(), atol=1e-12)
    bad = cv.pose_to_msg(pose)
    bad.orientation.x = bad.orientation.y = bad.orientation.z = bad.orientation.w = 0.0
    with pytest.raises(InputError, match="quaternion"):
        cv.msg_to_pose(bad)


def test_joint_state_to_robot_state_reorders_and_refuses_incomplete_or_stale_states() -> None:
    from sensor_msgs.msg import JointState

    from dreamup3d_perception.robot_filter import panda
    from workcell.constants import PANDA_JOINTS

    # the contract's joints are the movable joints of the URDF that the self-filter poses, in its order
    assert tuple(j.name for j in panda().joints if j.kind != "fixed") == PANDA_JOINTS
    T = np.eye(4)
    T[:3, 3] = [-0.55, 0.0, 0.0]
    value = {n: 0.1 * (k + 1) for k, n in enumerate(PANDA_JOINTS)}  # panda_joint1 0.1 ... panda_finger_joint2 0.9
    listed = ["panda_finger_joint2", "extra_joint", *reversed(PANDA_JOINTS[:-1])]  # any order, a joint more

    def msg(names, stamp=1_000_000_000):
        m = JointState(header=cv.make_header("", stamp), name=list(names),
                       position=[value.get(n, 7.0) for n in names])
        return deserialize_message(serialize_message(m), JointState)

    state = cv.joint_state_to_robot_state(msg(listed), T)
    np.testing.assert_allclose(state.joint_positions, 0.1 * np.arange(1, 10))
    np.testing.assert_array_equal(state.T_world_base, T)
    assert state.joint_positions.shape == (9,)
    # within the tolerance of the frame's stamp (either side) it is the frame's state; further away it is not
    for dt, usable in ((-100_000_000, True), (99_000_000, True), (101_000_000, False), (-150_000_000, False)):
        got = cv.joint_state_to_robot_state(msg(listed), T, stamp_ns=1_000_000_000 + dt, tolerance_ns=100_000_000)
        assert (got is not None) == usable, dt
    # a joint missing (the gripper on a topic of its own), or positions that do not match the names
    assert cv.joint_state_to_robot_state(msg(PANDA_JOINTS[:7]), T) is None
    short = msg(PANDA_JOINTS)
    short.position = list(short.position)[:8]
    assert cv.joint_state_to_robot_state(short, T) is None
    nan = msg(PANDA_JOINTS)
    nan.position = [float("nan")] + list(nan.position)[1:]
    assert cv.joint_state_to_robot_state(nan, T) is None


def test_detections_latents_markers_tf() -> None:
    from vision_msgs.msg import Detection3DArray

    scene = _scene()
    msg = deserialize_message(serialize_message(cv.scene_to_detection3d_array(scene, "world")), Detection3DArray)
    assert cv.stamp_to_ns(msg.header.stamp) == scene.stamp_ns
    objs = cv.detection3d_array_to_objects(msg)
    assert [o.id for o in objs] == ["1", "2"] and [o.mask_id for o in objs] == [1, 2]
    for a, b in zip(scene.objects, objs):
        np.testing.assert_allclose(b.pose.matrix(), a.pose.matrix(), atol=1e-12)
        np.testing.assert_allclose(b.size, a.size)
        assert b.class_id == a.class_id and b.score == pytest.approx(a.score)

    d2 = cv.scene_to_detection2d_array(scene, "camera_color_optical_frame")
    assert [d.id for d in d2.detections] == ["1", "2"]
    b1 = d2.detections[0].bbox  # from the mask: x 10..30, y 5..15
    assert (b1.center.position.x, b1.center.position.y, b1.size_x, b1.size_y) == (20.0, 10.0, 20.0, 10.0)
    assert d2.detections[1].bbox.size_y == 20.0  # given bbox2d wins

    lat = cv.scene_to_latents(scene)
    assert lat.dim == 8 and list(lat.ids) == ["1", "2"]
    back = cv.latents_to_dict(lat)
    np.testing.assert_array_equal(back["2"], -np.arange(8, dtype=np.float32))
    lat.data = lat.data[:-1]
    with pytest.raises(InputError, match="expected"):
        cv.latents_to_dict(lat)

    markers = cv.scene_to_markers(scene, "world", ns="perception").markers
    assert markers[0].action == markers[0].DELETEALL
    assert sorted(m.text for m in markers if m.text) == ["1", "2"]
    assert len({(m.ns, m.id) for m in markers}) == len(markers)

    tf = cv.scene_to_tf(scene, "world")
    assert [t.child_frame_id for t in tf.transforms] == ["object_1", "object_2"]
    assert all(t.header.frame_id == "world" for t in tf.transforms)

    li = cv.label_info(["mug", "bowl"], stamp_ns=3)
    assert [(c.class_id, c.class_name) for c in li.class_map] == [(0, "background"), (1, "mug"), (2, "bowl")]
    assert [c.class_name for c in cv.label_info({3: "mug"}).class_map] == ["background", "mug"]
    assert [c.class_name for c in cv.label_info([1, 2]).class_map] == ["background", "object_1", "object_2"]
    with pytest.raises(InputError):
        cv.label_info([70000])

    m = cv.mask_to_image(scene.instance_mask, 9, "camera_color_optical_frame")
    assert m.encoding == "16UC1"
    np.testing.assert_array_equal(cv.image_to_mask(m), scene.instance_mask)


def test_qos_profiles() -> None:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy, qos_profile_sensor_data

    s = qos.sensor_qos()
    assert s.reliability == qos_profile_sensor_data.reliability == ReliabilityPolicy.BEST_EFFORT
    assert s.depth == qos_profile_sensor_data.depth == 5
    latched = qos.latched_qos()
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL and latched.depth == 1
    assert qos.reliable_qos(3).reliability == ReliabilityPolicy.RELIABLE
    assert qos.describe_qos(s) == "best_effort volatile keep_last(5)"
    ok, why = qos.qos_compatible(s, qos.reliable_qos(5))
    assert not ok and "best effort" in why
    assert qos.qos_compatible(qos.reliable_qos(5), s) == (True, "")
    with pytest.raises(ValueError):
        qos.reliable_qos(0)


def test_node_stats_counts_and_builds_diagnostics() -> None:
    t = [100.0]
    stats = dg.NodeStats(name="/perception/dreamup3d", hardware_id="dreamup3d", window_s=5.0, clock=lambda: t[0])
    assert stats.level() == (dg.OK, "waiting for input")
    for k in range(11):
        stats.frame_in()
        stats.frame_out(latency_s=0.01 * (k + 1))
        t[0] += 0.1
    assert stats.rate_hz() == pytest.approx(10.0, rel=0.02)
    lat = stats.latency()
    assert lat["max"] == pytest.approx(0.11) and lat["mean"] == pytest.approx(0.06)
    assert stats.level()[0] == dg.OK
    stats.rejected(InputError("image encoding 'bgr8' not accepted"))
    stats.rejected(InputError("colour and depth stamps differ"))
    stats.rejected("no camera_info yet")
    stats.drop(2)
    s = stats.summary()
    assert s["rejected"] == {"InputError": 2, "no camera_info yet": 1} and s["dropped"] == 2
    assert stats.level()[0] == dg.WARN
    t[0] += 10.0  # problems leave the window
    assert stats.level()[0] == dg.OK
    stats.set_error("model not loaded")
    arr = stats.to_array(123)
    st = arr.status[0]
    assert st.level == bytes([dg.ERROR]) and st.message == "model not loaded" and st.name == "/perception/dreamup3d"
    vals = dg.status_values(st)
    assert vals["frames in"] == "11" and vals["rejected"] == "3" and vals["rejected: InputError"] == "2"
    assert vals["last rejection"] == "no camera_info yet"
