"""The apex_tracker node in its own process (through `workcell launch` and ros_ws/launch/apex.launch.yaml),
fed over real DDS with a pushing episode rendered here by sim_bridge.core: it must publish a mask,
detections and latents per frame with the input stamp, keep one track id on the pushed object, reset on
a time jump and keep running after a bad image (reported on /diagnostics)."""

from __future__ import annotations

import os
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / "ros_ws" / "launch" / "apex.launch.yaml"
CHECKPOINT = Path(os.environ.get("APEX_TEST_CHECKPOINT", REPO / "models" / "apex_cpu" / "model.pt"))
SIZE = 128  # the pushing data's resolution
EYE, TARGET = (0.70, 0.0, 0.70), (-0.15, 0.0, 0.0)  # the pushing dataset's camera


def render_push(seed: int = 2_000_123) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """(rgb, instance masks, robot masks) of a 20-frame push, from a test-split-range seed."""
    from sim_bridge.core import CameraConfig, SimConfig, Workcell
    from sim_bridge.core.motions import PushConfig, push_episode

    cam = CameraConfig.d435(SIZE, SIZE).look_at(EYE, TARGET)
    rgb, masks, robot = [], [], []
    with Workcell(SimConfig(seed=0)) as wc:
        for shot in push_episode(wc, seed, PushConfig(push_height=0.035), n_objects=2, camera=cam):
            rgb.append(shot.frame.rgb)
            masks.append(shot.instance_mask)
            robot.append(shot.robot_mask)
    return rgb, masks, robot


@pytest.mark.ros
def test_node_tracks_a_pushed_object_over_dds() -> None:
    if not CHECKPOINT.exists():
        pytest.skip(f"{CHECKPOINT} is not shipped")
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Detection2DArray
    from workcell_msgs.msg import ObjectLatents

    from workcell import constants as C
    from workcell.env import apply_ros_environment
    from workcell.launch.session import LaunchSession
    from workcell.ros.conversions import image_to_mask, latents_to_dict, numpy_to_image, stamp_to_ns
    from workcell.ros.diagnostics import status_values
    from workcell.ros.qos import reliable_qos, sensor_qos

    rgb, gt_masks, _ = render_push()
    # the pushed object: the one whose ground-truth centroid moves the most
    ids = sorted(set(np.unique(np.stack(gt_masks)).tolist()) - {0})
    centroids = {k: [np.argwhere(m == k).mean(0) for m in gt_masks if (m == k).sum() > 20] for k in ids}
    pushed = max(ids, key=lambda k: np.linalg.norm(centroids[k][-1] - centroids[k][0]) if len(centroids[k]) > 1 else 0)

    apply_ros_environment()
    with LaunchSession(LAUNCH, {"checkpoint": str(CHECKPOINT)}) as session:
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = rclpy.create_node("apex_test", context=context)
            ex = SingleThreadedExecutor(context=context)
            ex.add_node(node)
            got: dict[str, dict[int, object]] = {"mask": {}, "det": {}, "lat": {}}
            diags: list[dict[str, str]] = []

            def keep(kind):
                return lambda m: got[kind].__setitem__(stamp_to_ns(m.header.stamp), m)

            node.create_subscription(Image, "/apex/instance_mask", keep("mask"), sensor_qos())
            node.create_subscription(Detection2DArray, C.TOPIC_APEX_DETECTIONS, keep("det"), sensor_qos())
            node.create_subscription(ObjectLatents, "/apex/latents", keep("lat"), sensor_qos())

            def on_diag(m):
                for s in m.status:
                    if "apex" in s.name:
                        diags.append(status_values(s))

            node.create_subscription(DiagnosticArray, C.TOPIC_DIAGNOSTICS, on_diag, reliable_qos(10))
            pub = node.create_publisher(Image, C.TOPIC_COLOR_IMAGE, sensor_qos())

            def spin_until(pred, timeout):
                deadline = time.monotonic() + timeout
                while not pred() and time.monotonic() < deadline:
                    ex.spin_once(timeout_sec=0.05)
                return pred()

            assert spin_until(lambda: pub.get_subscription_count() > 0 and diags, 90), session.tail()
            t0 = 1_000_000_000_000
            stamps = [t0 + i * 100_000_000 for i in range(len(rgb))]  # 10 Hz
            for img, st in zip(rgb, stamps):
                pub.publish(numpy_to_image(img, "rgb8", st, C.FRAME_CAMERA_OPTICAL))
                # one frame at a time: wait for its mask (the node drops frames it cannot keep up with)
                spin_until(lambda st=st: st in got["mask"] and st in got["det"] and st in got["lat"], 15)
            done = [st for st in stamps if st in got["mask"] and st in got["det"] and st in got["lat"]]
            assert len(done) >= 0.9 * len(stamps), (len(done), session.tail())

            labels = []
            for i, st in enumerate(stamps):
                if st not in done:
                    continue
                mask = image_to_mask(got["mask"][st])
                det, lat = got["det"][st], latents_to_dict(got["lat"][st])
                assert mask.shape == (SIZE, SIZE) and got["mask"][st].header.frame_id == C.FRAME_CAMERA_OPTICAL
                det_ids = {d.id for d in det.detections}
                assert det_ids == set(lat) == {str(v) for v in np.unique(mask) if v != 0}
                assert all(v.shape == (32,) and np.isfinite(v).all() for v in lat.values())
                on_obj = mask[gt_masks[i] == pushed]
                if on_obj.size > 20:
                    labels.append(int(Counter(on_obj.tolist()).most_common(1)[0][0]))
            track, n = Counter(labels).most_common(1)[0]
            print(f"the pushed object's majority label per frame: {labels}")
            tracked = track != 0 and n >= 0.7 * len(labels)

            # a time jump backwards resets the tracks; a bad image is rejected and the node keeps running
            pub.publish(numpy_to_image(np.zeros((SIZE, SIZE), np.uint8), "mono8", t0 + 10**10, C.FRAME_CAMERA_OPTICAL))
            back = t0 - 10**9
            spin_until(lambda: False, 0.5)
            pub.publish(numpy_to_image(rgb[0], "rgb8", back, C.FRAME_CAMERA_OPTICAL))
            assert spin_until(lambda: back in got["mask"], 15), session.tail()

            def reported():
                return diags and int(diags[-1].get("rejected", 0)) >= 1 and int(diags[-1].get("resets on time jumps", 0)) >= 1

            assert spin_until(reported, 10), diags[-1:]
            from workcell.numerics import bf16_autocast  # the node says what its model computes in

            assert diags[-1].get("arithmetic") == ("bf16" if bf16_autocast(True, "cpu") else "fp32"), diags[-1]
            assert session.proc.poll() is None
        finally:
            # destroy the node before the context: a live participant would keep its publishers on
            # this test run's ROS domain and disturb the later tests (seen: recorded QoS, frames)
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown(context=context)
    # the pushed object keeps one non-zero track id over the episode
    assert tracked, f"the pushed object does not keep one non-zero track id: labels {labels}"
