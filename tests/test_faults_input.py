"""Fault injection on a running DreamUp3D perception node's input: frames this process publishes over DDS.

tests/test_dreamup3d_ros.py already sends a wrong colour encoding (mono8) and all-zero depth; here the stream
itself goes wrong: camera_info missing, camera_info changing size mid-stream, depth and colour of different
sizes, the colour encoding switching mid-stream, and a subscriber whose QoS cannot match the node's output."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from faults_support import CHECKPOINT, Probe, dreamup3d, wait_until

from workcell import constants as C

pytestmark = [pytest.mark.ros, pytest.mark.faults]


def test_bad_streams_are_rejected_and_the_node_keeps_answering(tmp_path: Path) -> None:
    """Each bad stream is rejected with its reason counted on /diagnostics (``rejected: <reason>``), the node keeps
    running and answers the next good frame; a colour encoding switch to bgr8 is either perceived or rejected by
    name, never a crash; a reliable subscriber to the best-effort /perception/objects is logged once, with the fix
    (subscribe best effort), and shown on /diagnostics."""
    if not CHECKPOINT.exists():
        pytest.skip(f"{CHECKPOINT} is not shipped")
    from sensor_msgs.msg import CameraInfo, Image
    from tf2_msgs.msg import TFMessage
    from vision_msgs.msg import Detection3DArray

    from workcell.ros.conversions import camera_model_to_info, matrix_to_transform_stamped, meters_to_depth_image
    from workcell.ros.conversions import numpy_to_image as to_image
    from workcell.ros.qos import latched_qos, reliable_qos, sensor_qos

    shot = _render()
    fr = shot.frame
    node_proc = dreamup3d(tmp_path / "perception.log")
    probe = Probe("fault_probe_input")
    try:
        probe.watch(C.TOPIC_PERCEPTION_OBJECTS, Detection3DArray)
        n = probe.node
        pub_c = n.create_publisher(Image, C.TOPIC_COLOR_IMAGE, sensor_qos())
        pub_d = n.create_publisher(Image, C.TOPIC_DEPTH_IMAGE, sensor_qos())
        pub_i = n.create_publisher(CameraInfo, C.TOPIC_RGBD_INFO, sensor_qos())
        pub_tf = n.create_publisher(TFMessage, C.TOPIC_TF_STATIC, latched_qos(1))
        pub_tf.publish(
            TFMessage(
                transforms=[matrix_to_transform_stamped(fr.T_world_camera, C.FRAME_WORLD, C.FRAME_CAMERA_OPTICAL, 0)]
            )
        )
        wait_until(
            lambda: pub_c.get_subscription_count() and pub_d.get_subscription_count() and probe.statuses("dreamup3d"),
            240,
            "the node subscribes",
            node_proc,
        )
        stamp = [3_000_000_000_000]

        def send(rgb=None, encoding="rgb8", depth=None, info=True, info_size=None) -> int:  # noqa: ANN001
            stamp[0] += 200_000_000
            t = stamp[0]
            if info:
                cam = camera_model_to_info(fr.camera, t)
                if info_size is not None:
                    cam.width, cam.height = info_size
                pub_i.publish(cam)
            pub_d.publish(meters_to_depth_image(fr.depth if depth is None else depth, t, C.FRAME_CAMERA_OPTICAL))
            pub_c.publish(to_image(fr.rgb if rgb is None else rgb, encoding, t, C.FRAME_CAMERA_OPTICAL))
            return t

        def rejected() -> dict[str, int]:
            s = probe.statuses("dreamup3d")
            values = s[-1][4] if s else {}
            return {k[len("rejected: ") :]: int(v) for k, v in values.items() if k.startswith("rejected: ")}

        def last_rejection() -> str:
            s = probe.statuses("dreamup3d")
            return s[-1][4].get("last rejection", "") if s else ""

        def answered(t: int) -> bool:
            with probe.lock:
                return any(st == t for _, st in probe.arrivals.get(C.TOPIC_PERCEPTION_OBJECTS, []))

        def expect_rejection(what: str, **frame) -> None:  # noqa: ANN003
            before = sum(rejected().values())
            for _ in range(3):  # best effort: resend if the frame was lost
                send(**frame)
                try:
                    wait_until(lambda: sum(rejected().values()) > before, 10, what, node_proc)
                    break
                except AssertionError:
                    continue
            assert sum(rejected().values()) > before, (what, rejected(), node_proc.tail())

        def expect_answer(what: str, **frame) -> int:  # noqa: ANN003
            for _ in range(3):
                t = send(**frame)
                try:
                    wait_until(lambda t=t: answered(t), 20, what, node_proc)
                    return t
                except AssertionError:
                    continue
            raise AssertionError(f"{what}: no output\n{node_proc.tail()}")

        # camera_info missing: no camera_info has come yet
        expect_rejection("frames without camera_info are rejected", info=False)
        assert "camera_info" in last_rejection().lower() or any("CameraInfo" in k for k in rejected()), rejected()
        expect_answer("a good frame after frames without camera_info")
        # camera_info changes size mid-stream
        expect_rejection("camera_info of another size is rejected", info_size=(320, 240))
        assert "camera_info is 320x240" in last_rejection(), last_rejection()
        expect_answer("a good frame after a camera_info of another size")
        # depth and colour of different sizes
        expect_rejection("depth smaller than colour is rejected", depth=fr.depth[::2, ::2].copy())
        assert "but depth is 320x240" in last_rejection(), last_rejection()
        expect_answer("a good frame after mismatched sizes")
        # the colour encoding switches mid-stream
        before = dict(rejected())
        t = send(rgb=np.ascontiguousarray(fr.rgb[..., ::-1]), encoding="bgr8")
        wait_until(lambda: answered(t) or rejected() != before, 20, "a bgr8 frame is perceived or rejected", node_proc)
        if not answered(t):
            assert "bgr8" in last_rejection() or "encoding" in last_rejection().lower(), (rejected(), last_rejection())
        expect_answer("a good rgb8 frame after the encoding switch")

        # a QoS mismatch: a reliable subscriber to the best-effort output
        mark = len(node_proc.text().splitlines())
        n.create_subscription(Detection3DArray, C.TOPIC_PERCEPTION_OBJECTS, lambda _m: None, reliable_qos(10))

        def qos_lines() -> list[str]:
            return [
                ln
                for ln in node_proc.text().splitlines()[mark:]
                if "incompatible" in ln and C.TOPIC_PERCEPTION_OBJECTS in ln
            ]

        wait_until(qos_lines, 20, "the QoS mismatch is logged", node_proc)
        t_qos = time.monotonic()
        for _ in range(3):
            expect_answer("good frames while the mismatched subscriber is there")
        lines = qos_lines()
        assert len(lines) == 1, lines  # once, not per message
        assert "best effort" in lines[0], lines[0]  # with the fix
        wait_until(
            lambda: any("incompatible QoS" in s[3] for s in probe.statuses("dreamup3d", after=t_qos - 5)),
            10,
            "the QoS mismatch is on /diagnostics",
            node_proc,
        )
        assert node_proc.alive()
    finally:
        probe.close()
        rc = node_proc.stop()
    assert "Traceback" not in node_proc.text(), node_proc.tail(60)
    assert rc == 0, node_proc.tail()


def _render():  # noqa: ANN202
    """One 640x480 render of a three-object scene from the dataset's front view."""
    from sim_bridge.core import CameraConfig, SimConfig, Workcell

    cam = CameraConfig.d435(640, 480).look_at((0.62, 0.0, 0.50), (0.0, 0.0, 0.03))
    with Workcell(SimConfig(seed=0)) as wc:
        wc.reset(seed=2_000_321, n_objects=3, object_set="train")
        return wc.render(camera=cam, noise=True)
