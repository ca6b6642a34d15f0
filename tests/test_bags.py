"""Bags without a ROS graph: writer -> other libraries, recovery, info, bad input, replay.

Bags are written with our BagWriter (mcap's Writer) and read back with rosbags and with
mcap-ros2-support's schema-driven decoder (what Foxglove does), never only with our own reader.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from workcell.bags.qos_yaml import adapt_request, latched_qos_dict, make_qos, sensor_qos_dict
from workcell.bags.synthetic import SyntheticConfig, T_world_camera, stamp_ns
from workcell.bags.synthetic_publisher import frame_messages, static_tf
from workcell.bags.writer import BagWriter, BagWriterConfig, TopicInfo
from workcell.constants import (
    TOPIC_COLOR_IMAGE,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH_IMAGE,
    TOPIC_DEPTH_INFO,
    TOPIC_GT_OBJECTS,
    TOPIC_PERCEPTION_OBJECTS,
    TOPIC_TF_STATIC,
)
from workcell.env import ros_environment
from workcell.errors import BagError

SMALL = replace(SyntheticConfig(), width=160, height_px=120)
TYPES = {
    TOPIC_COLOR_IMAGE: "sensor_msgs/msg/Image",
    TOPIC_DEPTH_IMAGE: "sensor_msgs/msg/Image",
    TOPIC_COLOR_INFO: "sensor_msgs/msg/CameraInfo",
    TOPIC_DEPTH_INFO: "sensor_msgs/msg/CameraInfo",
    TOPIC_GT_OBJECTS: "vision_msgs/msg/Detection3DArray",
    TOPIC_TF_STATIC: "tf2_msgs/msg/TFMessage",
}
WORKCELL = str(Path(sys.executable).parent / "workcell")


def write_synthetic_bag(path: Path, n_frames: int, cfg: SyntheticConfig = SMALL,
                        wcfg: BagWriterConfig | None = None,
                        tf_static_after: int = 0,
                        extra: dict[str, tuple[str, dict, list[tuple[int, object]]]] | None = None,
                        ) -> list[tuple[str, int, object, bytes]]:
    """A bag like a recorded camera session; returns [(topic, log_time, msg, cdr)] in write order.

    (The CDR bytes are kept: rclpy leaves padding uninitialised, so serialising the same
    message again need not give the same bytes.) ``tf_static_after``: log /tf_static after that
    many frames (a recorder that discovered the latched publisher late). ``extra``: more topics,
    {topic: (type, QoS profile dict, [(log time, message)])}, written after the frames."""
    written = []
    with BagWriter(path, wcfg) as bag:
        for topic, type_name in TYPES.items():
            qos = latched_qos_dict() if topic == TOPIC_TF_STATIC else sensor_qos_dict()
            bag.add_topic(TopicInfo(topic, type_name, [qos]))
        for topic, (type_name, qos, _) in (extra or {}).items():
            bag.add_topic(TopicInfo(topic, type_name, [qos]))
        tf = static_tf(cfg)
        data = serialize_message(tf)
        t_tf = cfg.start_ns if tf_static_after == 0 else stamp_ns(cfg, tf_static_after - 1) + 2_000_000
        bag.write(TOPIC_TF_STATIC, data, t_tf)
        written.append((TOPIC_TF_STATIC, t_tf, tf, data))
        for i in range(n_frames):
            for k, (topic, msg) in enumerate(frame_messages(cfg, i).items()):
                t = stamp_ns(cfg, i) + 1_000_000 + k * 1000  # received a little after the stamp
                data = serialize_message(msg)
                bag.write(topic, data, t)
                written.append((topic, t, msg, data))
        for topic, (_, _, messages) in (extra or {}).items():
            for t, msg in messages:
                data = serialize_message(msg)
                bag.write(topic, data, t)
                written.append((topic, t, msg, data))
    return written


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([WORKCELL, *args], capture_output=True, text=True, timeout=timeout,
                          env=ros_environment())


# --- round trips through other readers ---------------------------------------------------------


def test_written_bag_reads_back_with_rosbags_and_mcap_ros2(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / "bag"
    written = write_synthetic_bag(bag, 5)

    # rosbags: metadata.yaml, QoS, schemas (types come from the bag's own definitions)
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([bag], default_typestore=store) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == set(TYPES)
        assert {t: c.msgtype for t, c in conns.items()} == TYPES
        assert reader.message_count == len(written)
        tf_qos = conns[TOPIC_TF_STATIC].ext.offered_qos_profiles[0]
        assert (tf_qos.reliability.name, tf_qos.durability.name, tf_qos.depth) == ("RELIABLE", "TRANSIENT_LOCAL", 1)
        img_qos = conns[TOPIC_COLOR_IMAGE].ext.offered_qos_profiles[0]
        assert img_qos.reliability.name == "BEST_EFFORT"
        got = []
        for conn, t, raw in reader.messages():
            decoded = reader.deserialize(raw, conn.msgtype)  # rosbags' own CDR decoder
            got.append((conn.topic, t, bytes(raw), decoded))
    assert [(g[0], g[1]) for g in got] == [(w[0], w[1]) for w in written]
    for (topic, _, raw, decoded), (_, _, msg, data) in zip(got, written):
        assert raw == data
        assert deserialize_message(raw, type(msg)) == msg
        if topic == TOPIC_COLOR_IMAGE:
            assert (decoded.width, decoded.height, decoded.encoding) == (msg.width, msg.height, msg.encoding)
            assert bytes(decoded.data) == bytes(msg.data)
        if topic == TOPIC_GT_OBJECTS:
            assert [d.id for d in decoded.detections] == [d.id for d in msg.detections]

    # mcap + mcap-ros2-support: decodes from the ros2msg schema text alone (as Foxglove does)
    files = list(bag.glob("*.mcap"))
    assert len(files) == 1
    with open(files[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        n = 0
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            assert "offered_qos_profiles" in channel.metadata
            if channel.topic == TOPIC_COLOR_INFO:
                assert list(decoded.k) == list(written[1 + 2][2].k)
            n += 1
        assert n == len(written)
        summary = reader.get_summary()
        assert any(m.name == "rosbag2" for m in summary.metadata_indexes)


def test_metadata_yaml_is_rosbag2_version_9(tmp_path: Path) -> None:
    import yaml

    bag = tmp_path / "bag"
    written = write_synthetic_bag(bag, 2)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["ros_distro"] == "jazzy"
    assert info["message_count"] == len(written)
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts[TOPIC_COLOR_IMAGE] == 2 and counts[TOPIC_TF_STATIC] == 1
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"] for t in
           info["topics_with_message_count"]}
    assert qos[TOPIC_TF_STATIC][0]["durability"] == "transient_local"
    assert info["relative_file_paths"] == [f"{bag.name}_0.mcap"]
    assert info["duration"]["nanoseconds"] == written[-1][1] - written[0][1]


def test_zstd_bag_reads_back_with_rosbags(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Reader

    bag = tmp_path / "bag"
    written = write_synthetic_bag(bag, 4, wcfg=BagWriterConfig(compression="zstd"))
    with Reader(bag) as reader:
        raws = [bytes(raw) for _, _, raw in reader.messages()]
    assert raws == [w[3] for w in written]


# --- QoS choice --------------------------------------------------------------------------------


def test_recorder_requests_what_every_publisher_offers() -> None:
    rel, be = make_qos("reliable"), make_qos("best_effort")
    tl = latched_qos_dict()
    assert adapt_request([rel, rel], 30)[0]["reliability"] == "reliable"
    req, warnings = adapt_request([rel, be], 30)
    assert req["reliability"] == "best_effort" and warnings  # mixed: logged
    req, _ = adapt_request([tl], 30)
    assert (req["reliability"], req["durability"]) == ("reliable", "transient_local")
    req, warnings = adapt_request([tl, rel], 30)
    assert req["durability"] == "volatile" and warnings


# --- recovery ----------------------------------------------------------------------------------


def _kill_copy(bag: Path, dst: Path, keep_bytes: int) -> Path:
    """What a SIGKILL leaves: the first keep_bytes of the .mcap, no metadata.yaml."""
    dst.mkdir()
    src = next(bag.glob("*.mcap"))
    with open(src, "rb") as f:
        (dst / src.name).write_bytes(f.read(keep_bytes))
    return dst


@pytest.mark.parametrize("fraction", [0.35, 0.8])
def test_recover_keeps_everything_before_the_last_incomplete_chunk(tmp_path: Path, fraction: float) -> None:
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    bag = tmp_path / "bag"
    chunk = 64 * 1024  # a 160x120 frame is ~77 KB: about one frame per chunk
    written = write_synthetic_bag(bag, 12, wcfg=BagWriterConfig(chunk_size=chunk))
    size = next(bag.glob("*.mcap")).stat().st_size
    # the chunks that are complete within the first `cut` bytes
    cut = int(size * fraction)
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        complete = [c for c in reader.get_summary().chunk_indexes
                    if c.chunk_start_offset + c.chunk_length <= cut]
        in_complete = sum(1 for m in reader.iter_messages(log_time_order=False)
                          if any(c.message_start_time <= m[2].log_time <= c.message_end_time for c in complete))
    damaged = _kill_copy(bag, tmp_path / "killed", cut)
    result = run_cli("bag", "info", str(damaged))
    assert result.returncode != 0 and "recover" in result.stderr and "Traceback" not in result.stderr

    result = run_cli("bag", "recover", str(damaged))
    assert result.returncode == 0, result.stderr
    with Reader(damaged) as reader:  # rosbags opens the recovered bag
        raws = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    # a prefix of what was written, holding every message of the complete chunks
    assert raws == [(t, lt, data) for t, lt, _, data in written[: len(raws)]]
    assert len(raws) >= in_complete > 0
    # at most the chunk being written is lost: its messages are < chunk_size bytes in total
    lost = written[len(raws):]
    assert sum(len(w[3]) for w in lost[1:]) < chunk + size - cut
    assert qos[TOPIC_TF_STATIC][0].durability.name == "TRANSIENT_LOCAL"
    assert (damaged / "metadata.yaml").exists()
    assert any(p.name.endswith(".mcap.damaged") for p in damaged.iterdir())
    info = run_cli("bag", "info", str(damaged))
    assert info.returncode == 0 and TOPIC_COLOR_IMAGE in info.stdout


# --- info ----------------------------------------------------------------------------------------


def test_info_counts_rates_and_gaps(tmp_path: Path) -> None:
    from std_msgs.msg import String

    from workcell.bags.info import bag_stats

    bag = tmp_path / "bag"
    period = 33_333_333
    times = [i * period for i in range(100) if not 40 <= i < 45]  # 5 messages missing
    with BagWriter(bag) as w:
        w.add_topic(TopicInfo("/chatter", "std_msgs/msg/String", [sensor_qos_dict()]))
        for t in times:
            w.write("/chatter", serialize_message(String(data="x")), 1_000_000_000 + t)
    stats = bag_stats(bag)
    (topic,) = stats.topics
    assert topic.count == 95 and topic.type == "std_msgs/msg/String"
    assert topic.median_period_s == pytest.approx(period * 1e-9, rel=1e-6)
    assert topic.gaps == 1 and topic.estimated_missing == 5
    assert topic.max_gap_s == pytest.approx(6 * period * 1e-9, rel=1e-6)
    assert stats.duration_s == pytest.approx(99 * period * 1e-9, rel=1e-6)
    assert topic.frequency_hz == pytest.approx(94 / (99 * period * 1e-9), rel=1e-6)
    out = run_cli("bag", "info", str(bag))
    assert out.returncode == 0 and "/chatter" in out.stdout and "95" in out.stdout


# --- bad input ----------------------------------------------------------------------------------


def _assert_clean_error(result: subprocess.CompletedProcess, words: str) -> None:
    assert result.returncode != 0
    assert "Traceback" not in result.stderr, result.stderr
    lines = [ln for ln in result.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert words in lines[0], lines[0]


def test_bad_input_gives_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "bag"
    write_synthetic_bag(bag, 2)
    (tmp_path / "empty").mkdir()
    truncated = tmp_path / "truncated"
    shutil.copytree(bag, truncated)
    mcap = next(truncated.glob("*.mcap"))
    os.truncate(mcap, mcap.stat().st_size // 2)  # metadata.yaml still there: a cut file

    # as separate processes: exit status and stderr as a user sees them
    _assert_clean_error(run_cli("bag", "info", str(tmp_path / "missing")), "no such bag directory")
    _assert_clean_error(run_cli("bag", "info", str(truncated)), "truncated")
    _assert_clean_error(run_cli("play", str(bag), "--topics", "/nope"), "unknown topic")
    _assert_clean_error(
        run_cli("replay", str(bag), "--through", "depth_threshold", "-o", str(tmp_path / "o"),
                "--color-topic", "/nope"),
        "unknown topic",
    )
    # the same dispatcher in-process (quicker) for the other cases
    from workcell.cli.main import main

    cases = [
        (["bag", "info", str(tmp_path / "empty")], "not a bag"),
        (["play", str(tmp_path / "missing")], "no such bag directory"),
        (["bag", "recover", str(tmp_path / "empty")], "not a bag"),
        (["bag", "recover", str(bag)], "nothing to recover"),
        (["replay", str(tmp_path / "empty"), "--through", "depth_threshold", "-o", str(tmp_path / "o2")], "not a bag"),
        (["replay", str(bag), "--through", "nope", "-o", str(tmp_path / "o3")], "unknown pipeline"),
        (["replay", str(bag), "--through", "depth_threshold", "-o", str(tmp_path / "o4"), "--joint-state-tolerance",
          "-1"], "--joint-state-tolerance must be >= 0"),
    ]
    for argv, words in cases:
        capsys.readouterr()
        assert main(argv) != 0, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], (argv, err)
    with pytest.raises(BagError, match="already exists"):
        BagWriter(bag).open()


# --- replay --------------------------------------------------------------------------------------


def test_replay_is_deterministic_and_follows_the_contract(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Reader
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Detection3DArray

    bag = tmp_path / "bag"
    n = 6
    write_synthetic_bag(bag, n)
    outs = []
    for k in range(2):  # two processes: equal messages must give equal bytes (CDR padding)
        out = tmp_path / f"run{k}" / "out"
        result = run_cli("replay", str(bag), "--through", "depth_threshold", "-o", str(out), "--seed", "3")
        assert result.returncode == 0, result.stderr
        assert f"{n} frames processed" in result.stdout
        with Reader(out) as reader:
            outs.append([(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()])
    assert outs[0] == outs[1]
    assert next((tmp_path / "run0/out").glob("*.mcap")).read_bytes() == next(
        (tmp_path / "run1/out").glob("*.mcap")).read_bytes()

    msgs = outs[0]
    by_topic: dict[str, list] = {}
    for topic, t, raw in msgs:
        by_topic.setdefault(topic, []).append((t, raw))
    for topic in ("/perception/instance_mask", "/perception/objects", "/perception/latents",
                  "/perception/markers", "/perception/label_info", "/tf"):
        assert len(by_topic[topic]) == n, topic
    assert len(by_topic[TOPIC_COLOR_IMAGE]) == n  # originals copied
    colours = [deserialize_message(r, Image) for _, r in by_topic[TOPIC_COLOR_IMAGE]]
    masks = [deserialize_message(r, Image) for _, r in by_topic["/perception/instance_mask"]]
    for c, m in zip(colours, masks):
        assert m.header == c.header and m.encoding == "16UC1"
    # the boxes are found where the synthetic scene put them (world frame, on the table)
    from workcell.bags.synthetic import frame, intrinsics

    det = deserialize_message(by_topic[TOPIC_PERCEPTION_OBJECTS][0][1], Detection3DArray)
    assert det.header.frame_id == "world" and len(det.detections) == SMALL.n_boxes
    _, _, gt_mask = frame(SMALL, 0)
    K, T = intrinsics(SMALL), T_world_camera(SMALL)
    centres = np.array([[d.bbox.center.position.x, d.bbox.center.position.y] for d in det.detections])
    matched = set()
    for k in range(SMALL.n_boxes):  # every synthetic box has its own detection, 1 cm away at most
        vs, us = np.nonzero(gt_mask == k + 1)
        z_cam = SMALL.camera_height_m - SMALL.box_height_m * (1 + k % 2)
        u, v = (us.min() + us.max() + 1) / 2, (vs.min() + vs.max() + 1) / 2
        p_cam = np.array([(u - K[0, 2]) * z_cam / K[0, 0], (v - K[1, 2]) * z_cam / K[1, 1], z_cam])
        p_world = T[:3, :3] @ p_cam + T[:3, 3]
        j = int(np.argmin(np.linalg.norm(centres - p_world[:2], axis=1)))
        assert np.linalg.norm(centres[j] - p_world[:2]) < 0.01
        assert det.detections[j].bbox.size.z == pytest.approx(SMALL.box_height_m * (1 + k % 2), abs=0.003)
        matched.add(j)
    assert len(matched) == SMALL.n_boxes
    # the instance mask labels the same pixels as the scene's own mask, up to the numbering
    from workcell.ros.conversions import image_to_mask

    pred = image_to_mask(masks[0])
    for k in range(1, SMALL.n_boxes + 1):
        labels = np.unique(pred[gt_mask == k])
        assert labels.size == 1 and labels[0] != 0
        assert np.array_equal(pred == labels[0], gt_mask == k)


def test_replay_gives_each_frame_the_joint_state_nearest_its_stamp(tmp_path: Path) -> None:
    """A bag with /joint_states and world <- panda_link0 on /tf_static: a frame with a complete joint state
    within the tolerance of its stamp carries the robot's state (positions in RobotState's joint order, the
    base's pose), as the node gives it; the others are processed without one and counted."""
    from collections import Counter

    from sensor_msgs.msg import JointState
    from tf2_msgs.msg import TFMessage

    from workcell.bags.frames import FrameAssembler, iter_rgbd_frames
    from workcell.bags.reader import BagReader
    from workcell.bags.replay import (
        NO_JOINT_STATE,
        NO_ROBOT_BASE,
        WITH_ROBOT,
        JointStates,
        ReplayConfig,
        replay,
        robot_state_of,
    )
    from workcell.constants import FRAME_ROBOT_BASE, FRAME_WORLD, PANDA_JOINTS, TOPIC_JOINT_STATES
    from workcell.ros.conversions import make_header, matrix_to_transform_stamped
    from workcell.ros.tf_buffer import TfBuffer

    T_base = np.eye(4)
    T_base[:3, 3] = [-0.55, 0.1, 0.0]
    value = {n: 0.1 * (k + 1) for k, n in enumerate(PANDA_JOINTS)}

    listed = tuple(reversed(PANDA_JOINTS))  # a driver may list the joints in any order

    def joints(stamp: int, names: tuple[str, ...] = listed) -> JointState:
        return JointState(header=make_header("", stamp), name=list(names), position=[value[n] for n in names])

    ms = 1_000_000
    # frames 0 and 1: a joint state 5 ms after them; frame 2: none within 10 ms (frame 1's is 28 ms away at 30 Hz);
    # frame 3: one at its stamp that lacks a finger joint. Logged after the frames, as a late recorder might.
    states = [joints(stamp_ns(SMALL, i) + 5 * ms) for i in (0, 1)] + [joints(stamp_ns(SMALL, 3), PANDA_JOINTS[:8])]
    base = TFMessage(transforms=[matrix_to_transform_stamped(T_base, FRAME_WORLD, FRAME_ROBOT_BASE, SMALL.start_ns)])
    end = stamp_ns(SMALL, 4)
    bag = tmp_path / "bag"
    write_synthetic_bag(bag, 4, extra={
        TOPIC_JOINT_STATES: ("sensor_msgs/msg/JointState", make_qos("reliable", "volatile", "keep_last", 10),
                             [(end + k, m) for k, m in enumerate(states)]),
        TOPIC_TF_STATIC: ("tf2_msgs/msg/TFMessage", latched_qos_dict(), [(end + 10, base)]),
    })
    cfg = ReplayConfig(pipeline="depth_threshold", output=str(tmp_path / "out"), joint_state_tolerance_ns=10 * ms,
                       progress=False)
    report = replay(bag, cfg)
    assert report.frames == 4 and report.notes[WITH_ROBOT] == 2 and report.notes[NO_JOINT_STATE] == 2, report.notes
    assert f"2 {WITH_ROBOT}" in report.summary()

    frames = list(iter_rgbd_frames(bag))
    assembler = FrameAssembler()
    with BagReader(bag) as reader:
        assembler.preload_static(reader)
        states_of_bag = JointStates(reader)
    assert len(states_of_bag) == 3
    notes: Counter = Counter()
    robot = robot_state_of(frames[1], states_of_bag, assembler.tf, cfg, notes)
    np.testing.assert_allclose(robot.joint_positions, 0.1 * np.arange(1, 10))
    np.testing.assert_allclose(robot.T_world_base, T_base, atol=1e-12)
    assert robot_state_of(frames[2], states_of_bag, assembler.tf, cfg, notes) is None
    assert robot_state_of(frames[3], states_of_bag, assembler.tf, cfg, notes) is None
    assert robot_state_of(frames[0], states_of_bag, TfBuffer(), cfg, notes) is None  # no base on TF
    assert notes == Counter({WITH_ROBOT: 1, NO_JOINT_STATE: 2, NO_ROBOT_BASE: 1})


def test_reader_opens_a_bag_written_by_rosbags(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from workcell.bags.info import bag_stats
    from workcell.bags.reader import BagReader

    store = get_typestore(Stores.ROS2_JAZZY)
    bag = tmp_path / "by_rosbags"
    written = []
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(TOPIC_COLOR_INFO, "sensor_msgs/msg/CameraInfo", typestore=store)
        for i, msg in enumerate(frame_messages(SMALL, k)[TOPIC_COLOR_INFO] for k in range(5)):
            data = serialize_message(msg)
            w.write(conn, 1_000 + i, data)
            written.append(data)
    with BagReader(bag) as reader:
        assert reader.topics[TOPIC_COLOR_INFO].type == "sensor_msgs/msg/CameraInfo"
        assert [m.data for m in reader.messages()] == written
    assert bag_stats(bag).topics[0].count == 5


def test_replay_of_a_real_realsense_frame(tmp_path: Path, shared_dir: Path) -> None:
    """A real D435 frame (GraspNet-1Billion, research use) in a bag with realsense-ros topic
    names, the aligned stream's camera_info only (as realsense-ros publishes it with align_depth)
    and no TF: the replay runs with its default topics, with outputs in the camera frame."""
    import scipy.io as sio
    from PIL import Image as PILImage
    from vision_msgs.msg import Detection3DArray

    from workcell.records import CameraModel
    from workcell.ros.conversions import camera_model_to_info, numpy_to_image

    src = shared_dir / "realdata" / "graspnet-1frame"
    if not src.exists():
        pytest.skip("graspnet-1frame is absent")
    rgb = np.array(PILImage.open(src / "color.png").convert("RGB"))
    depth = np.array(PILImage.open(src / "depth.png")).astype(np.uint16)
    K = sio.loadmat(src / "meta.mat")["intrinsic_matrix"]
    frame_id = "camera_color_optical_frame"
    t = 1_700_000_000_000_000_000
    cam = CameraModel(rgb.shape[1], rgb.shape[0], K, frame_id=frame_id)
    bag = tmp_path / "realsense"
    with BagWriter(bag) as w:
        for topic, msg in ((TOPIC_COLOR_IMAGE, numpy_to_image(rgb, "rgb8", t, frame_id)),
                           (TOPIC_DEPTH_IMAGE, numpy_to_image(depth, "16UC1", t, frame_id)),
                           (TOPIC_DEPTH_INFO, camera_model_to_info(cam, t))):
            w.add_topic(TopicInfo(topic, TYPES[topic], [sensor_qos_dict()]))
            w.write(topic, serialize_message(msg), t)
    out = tmp_path / "out"
    result = run_cli("replay", str(bag), "--through", "depth_threshold", "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert "1 frames processed" in result.stdout and "without a world transform" in result.stdout
    from workcell.bags.reader import BagReader

    with BagReader(out) as reader:
        (det,) = [deserialize_message(m.data, Detection3DArray) for m in reader.messages([TOPIC_PERCEPTION_OBJECTS])]
    assert det.header.frame_id == frame_id and det.header.stamp.sec == t // 1_000_000_000
    assert len(det.detections) >= 1  # objects stand out of the table in the real depth


def test_player_qos_choice_and_override_file(tmp_path: Path) -> None:
    from workcell.bags.player_node import load_qos_overrides
    from workcell.bags.qos_yaml import adapt_offer

    assert adapt_offer([latched_qos_dict()])["durability"] == "transient_local"
    assert adapt_offer([sensor_qos_dict(), sensor_qos_dict()])["reliability"] == "best_effort"
    mixed = adapt_offer([sensor_qos_dict(), make_qos("reliable")])
    assert (mixed["reliability"], mixed["durability"]) == ("reliable", "volatile")
    good = tmp_path / "qos.yaml"
    good.write_text("/camera/camera/color/image_raw: {reliability: best_effort, history: keep_last, depth: 3}\n")
    over = load_qos_overrides(str(good))
    assert over[TOPIC_COLOR_IMAGE]["reliability"] == "best_effort" and over[TOPIC_COLOR_IMAGE]["depth"] == 3
    bad = tmp_path / "bad.yaml"
    bad.write_text("/x: {reliability: sometimes}\n")
    with pytest.raises(BagError, match="reliability"):
        load_qos_overrides(str(bad))
    with pytest.raises(BagError, match="no such QoS override file"):
        load_qos_overrides(str(tmp_path / "none.yaml"))


def test_iter_rgbd_frames_pairs_by_stamp_and_composes_tf(tmp_path: Path) -> None:
    from workcell.bags.frames import iter_rgbd_frames
    from workcell.bags.synthetic import frame, intrinsics

    bag = tmp_path / "bag"
    write_synthetic_bag(bag, 4)
    frames = list(iter_rgbd_frames(bag))
    assert [f.stamp_ns for f in frames] == [stamp_ns(SMALL, i) for i in range(4)]
    for i, f in enumerate(frames):
        rgb, depth_mm, _ = frame(SMALL, i)
        assert np.array_equal(f.rgb, rgb)
        assert np.allclose(f.depth, depth_mm * 0.001, atol=1e-6)
        assert np.allclose(f.camera.K, intrinsics(SMALL))
        # world -> camera_link -> camera_color_optical_frame, composed from /tf_static
        assert np.allclose(f.T_world_camera, T_world_camera(SMALL), atol=1e-9)
    from workcell.bags.frames import FrameConfig

    with pytest.raises(BagError, match="unknown topic"):
        next(iter_rgbd_frames(bag, FrameConfig(color_topic="/nope")))


def test_tf_static_logged_after_the_first_frames_still_applies_to_them(tmp_path: Path) -> None:
    """A late-joining recorder logs the latched /tf_static after some images (a CI demo bag):
    static transforms hold for all time, so every frame gets its world transform."""
    from rearrange_planner.frames import frame_from_bag
    from workcell.bags.frames import iter_rgbd_frames

    bag = tmp_path / "bag"
    write_synthetic_bag(bag, 4, tf_static_after=2)
    frames = list(iter_rgbd_frames(bag))
    assert len(frames) == 4
    for f in frames:
        assert f.T_world_camera is not None and np.allclose(f.T_world_camera, T_world_camera(SMALL), atol=1e-9)
    assert np.allclose(frame_from_bag(bag).T_world_camera, T_world_camera(SMALL), atol=1e-9)
