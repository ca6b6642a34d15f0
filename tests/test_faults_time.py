"""Fault injection on time: a bag looped by ``workcell play --loop --clock`` through the APEX and DreamUp3D nodes,
both on use_sim_time. At every loop the frame stamps and /clock go back to the bag's start."""

from __future__ import annotations

from pathlib import Path

import pytest
from faults_support import BIN, CHECKPOINT, CONFIG, REPO, Probe, Proc, dreamup3d, wait_until, workcell_run

from workcell import constants as C

pytestmark = [pytest.mark.ros, pytest.mark.faults]

APEX_CHECKPOINT = REPO / "models" / "apex_cpu" / "model.pt"
RATE_HZ = 2.5


def _bag(path: Path) -> int:
    """A bag of two scenes (2 objects, then 3 others), 4 frames each at RATE_HZ; returns the first stamp."""
    from rclpy.serialization import serialize_message
    from tf2_msgs.msg import TFMessage

    from sim_bridge.core import CameraConfig, SimConfig, Workcell
    from workcell.bags.qos_yaml import latched_qos_dict, sensor_qos_dict
    from workcell.bags.writer import BagWriter, TopicInfo
    from workcell.ros.conversions import camera_model_to_info, matrix_to_transform_stamped, meters_to_depth_image
    from workcell.ros.conversions import numpy_to_image as to_image

    cam = CameraConfig.d435(640, 480).look_at((0.62, 0.0, 0.50), (0.0, 0.0, 0.03))
    shots = []
    with Workcell(SimConfig(seed=0)) as wc:
        for seed, n in ((2_000_321, 2), (2_000_322, 3)):
            wc.reset(seed=seed, n_objects=n, object_set="train")
            shots += [wc.render(camera=cam, noise=True) for _ in range(4)]
    t0 = 4_000_000_000_000
    sensor = [sensor_qos_dict()]
    with BagWriter(path) as bag:
        for topic, typ in (
            (C.TOPIC_COLOR_IMAGE, "sensor_msgs/msg/Image"),
            (C.TOPIC_DEPTH_IMAGE, "sensor_msgs/msg/Image"),
            (C.TOPIC_COLOR_INFO, "sensor_msgs/msg/CameraInfo"),
            (C.TOPIC_RGBD_INFO, "sensor_msgs/msg/CameraInfo"),
        ):
            bag.add_topic(TopicInfo(topic, typ, sensor))
        bag.add_topic(TopicInfo(C.TOPIC_TF_STATIC, "tf2_msgs/msg/TFMessage", [latched_qos_dict()]))
        T = shots[0].frame.T_world_camera
        tf = TFMessage(transforms=[matrix_to_transform_stamped(T, C.FRAME_WORLD, C.FRAME_CAMERA_OPTICAL, t0)])
        bag.write(C.TOPIC_TF_STATIC, serialize_message(tf), t0 - 1)
        for i, shot in enumerate(shots):
            t = t0 + int(i * 1e9 / RATE_HZ)
            fr = shot.frame
            info = serialize_message(camera_model_to_info(fr.camera, t))
            bag.write(C.TOPIC_COLOR_INFO, info, t)
            bag.write(C.TOPIC_RGBD_INFO, info, t)
            bag.write(
                C.TOPIC_DEPTH_IMAGE, serialize_message(meters_to_depth_image(fr.depth, t, C.FRAME_CAMERA_OPTICAL)), t
            )
            bag.write(C.TOPIC_COLOR_IMAGE, serialize_message(to_image(fr.rgb, "rgb8", t, C.FRAME_CAMERA_OPTICAL)), t)
    return t0


def _loops(arrivals: list[tuple[int, list[str]]]) -> list[list[tuple[int, list[str]]]]:
    """Outputs [(stamp, ids)] in arrival order, split where the stamp goes back (a new loop of the bag)."""
    loops: list[list[tuple[int, list[str]]]] = []
    last = None
    for stamp, ids in arrivals:
        if last is None or stamp < last:
            loops.append([])
        loops[-1].append((stamp, ids))
        last = stamp
    return loops


def test_looped_bag_resets_apex_and_dreamup3d(tmp_path: Path) -> None:
    """At every loop of the bag (stamps and /clock back to its start) both nodes reset their state and say so: one
    "time jump" log line per loop and the "resets on time jumps" count on /diagnostics; no id is carried across
    the jump: the first frame of every loop gets the ids the first frame of the first loop got (a tracker that
    kept its tracks would match or renumber them after the second scene)."""
    for ckpt in (CHECKPOINT, APEX_CHECKPOINT):
        if not ckpt.exists():
            pytest.skip(f"{ckpt} is not shipped")
    from vision_msgs.msg import Detection2DArray, Detection3DArray

    from workcell.ros.conversions import stamp_to_ns

    bag = tmp_path / "two_scenes"
    t0 = _bag(bag)
    perception = dreamup3d(tmp_path / "dreamup3d.log", use_sim_time=True)
    apex = workcell_run(
        "apex_tracker",
        "apex_tracker",
        {"checkpoint": str(APEX_CHECKPOINT), "use_sim_time": True},
        tmp_path / "apex.log",
        CONFIG / "apex.yaml",
    )
    probe = Probe("fault_probe_time")
    outputs: dict[str, list[tuple[int, list[str]]]] = {"dreamup3d": [], "apex": []}

    def keep(name: str):  # noqa: ANN202
        return lambda m: outputs[name].append((stamp_to_ns(m.header.stamp), sorted(d.id for d in m.detections)))

    from workcell.ros.qos import sensor_qos

    probe.node.create_subscription(Detection3DArray, C.TOPIC_PERCEPTION_OBJECTS, keep("dreamup3d"), sensor_qos())
    probe.node.create_subscription(Detection2DArray, C.TOPIC_APEX_DETECTIONS, keep("apex"), sensor_qos())
    player = None
    try:
        wait_until(
            lambda: probe.statuses("dreamup3d") and probe.statuses("apex"), 240, "both nodes are up", perception, apex
        )
        player = Proc(
            [str(BIN / "workcell"), "play", str(bag), "--loop", "--clock", "--wait-for-subscribers", "60"],
            tmp_path / "play.log",
        )

        def loops_done(name: str) -> int:
            return len(_loops(list(outputs[name])))

        wait_until(
            lambda: loops_done("dreamup3d") >= 3 and loops_done("apex") >= 3,
            180,
            "both nodes perceive three loops of the bag",
            perception,
            apex,
            player,
        )
        assert perception.alive() and apex.alive()
    finally:
        if player is not None:
            player.stop()
        probe.close()
        rcs = {"dreamup3d": perception.stop(), "apex": apex.stop()}
    for name, proc in (("dreamup3d", perception), ("apex", apex)):
        text = proc.text()
        assert rcs[name] == 0 and "Traceback" not in text, proc.tail(60)
        jumps = [ln for ln in text.splitlines() if "time jump (" in ln]
        loops = _loops(outputs[name])
        assert len(jumps) >= len(loops) - 1 >= 2, (name, jumps, [len(lp) for lp in loops])
        statuses = probe.statuses(name)
        assert max(int(s[4].get("resets on time jumps", 0)) for s in statuses) >= 2, statuses[-1]
        firsts = [lp[0][1] for lp in loops]
        assert firsts[0], (name, loops[0])  # the first scene's objects were perceived
        # a loop whose first output is of the first scene gets the first loop's ids; a loaded node may first perceive
        # the second scene, and DreamUp3D then numbers its objects afresh from 1 (carried ids would go on from the
        # previous loop's)
        scene_of = [(lp[0][0] - t0) * RATE_HZ // 1e9 // 4 for lp in loops]
        assert scene_of[0] == 0, (name, loops[0])
        for scene, f in zip(scene_of[1:], firsts[1:]):
            if scene == 0:
                assert f == firsts[0], (name, firsts, loops)
            elif name == "dreamup3d":
                assert set(f) == {str(i) for i in range(1, len(f) + 1)}, (name, firsts, loops)
